"""Every notebook runs headless through papermill at quick scale and writes
its artefacts; a bad parameter stops a notebook with a clear message; the
committed notebooks are stripped and follow the parameters convention.

The quick run is the README's own command, ``sfo-repro reproduce --quick
--out DIR`` (tests/test_readme.py checks that the README prints it), so the
notebooks share the simulation cache, the default one under .cache/.
"""

import json

import nbformat
import pandas as pd
import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.paths import REPO_ROOT, notebooks_dir
from sfo_repro.notebook_params import SAME
from sfo_repro.reproduce import KERNEL_NAME, NOTEBOOKS, reproduce
from sfo_repro.report import claims, tables

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_every_artefact_exists_and_is_listed(quick_run):
    out, manifest = quick_run
    listed = {a["path"]: a["notebook"] for a in manifest["artefacts"]}
    on_disk = json.loads((out / "MANIFEST.json").read_text())
    assert on_disk["quick"] is True
    for spec in NOTEBOOKS:
        for name in spec.artefacts:
            path = out / name
            assert path.exists() and path.stat().st_size > 100, name
            assert listed[name] == f"notebooks/{spec.file}"
            stem = name.rsplit(".", 1)[0]
            text = (out / f"{stem}.provenance.json").read_text()
            prov = json.loads(text)
            assert prov["notebook"].startswith(spec.file.split(".")[0]) and "git" in prov and "versions" in prov
            assert str(REPO_ROOT.resolve()) not in text, f"{stem}: an absolute path of this machine"
        assert (out / "notebooks" / spec.file).exists()
        assert set(manifest["seconds"]) >= {spec.name}


def test_tables_have_expected_shape(quick_run):
    out, _ = quick_run
    t2 = pd.read_csv(out / "table2.csv")
    assert len(t2) == 16 and list(t2.columns) == list(tables.TABLE2_COLUMNS)
    assert set(t2["env"]) == {"type", "placement", "both", "egad"}
    assert (t2["mpph"] > 0).all() and t2["sfr_paper"].notna().all()
    t3 = pd.read_csv(out / "table3.csv")
    assert list(t3["radius"]) == [0.005, 0.015, 0.03, 0.045]
    assert t3["posp_paper"].tolist() == [0.55, 0.53, 0.49, 0.44]
    corr = pd.read_csv(out / "table3_correlation.csv")
    assert set(corr["paper_sign"]) == {"negative"} and len(corr) == 8
    t1 = pd.read_csv(out / "table1.csv")
    assert t1["count"].sum() == 76 * 2  # each failure in the gripper rows and in its mode row
    t1s = pd.read_csv(out / "table1_sim.csv")
    assert t1s.loc[t1s["section"] == "gripper", "percent"].sum() == pytest.approx(100.0, abs=0.2)
    sig = pd.read_csv(out / "significance.csv")
    assert len(sig) == 4 * 3 + 4  # 4 envs x 3 non-Markov policies (paired) + 4 physical (independent)
    assert set(sig["design"]) == {"paired", "independent"} and sig["p_mpph_holm"].dropna().between(0, 1).all()
    power = pd.read_csv(out / "power.csv")
    assert power.iloc[0]["policy"] == "swap" and power.iloc[0]["heaps_per_policy"] >= 2
    fig5 = pd.read_csv(out / "fig5_physical.csv")
    assert list(fig5["policy"]) == ["markov", "cluster", "cache", "circle", "swap"]


def test_claims_have_a_verdict_each(quick_run):
    out, _ = quick_run
    c = pd.read_csv(out / "claims.csv")
    assert list(c.columns) == list(claims.CLAIM_COLUMNS) + list(claims.ROBUSTNESS_COLUMNS)
    assert set(c["robust"]) <= {"yes", "no", "not studied"}, set(c["robust"])
    assert (c.loc[c["id"].str.startswith("II-"), "robust"] != "not studied").all()
    assert set(c["direction"]) | set(c["magnitude"]) <= set(claims.ALL_VERDICTS)
    from verdicts import recheck

    for _, r in c.iterrows():  # each verdict follows from its own row
        assert recheck(r) == (r["direction"], r["magnitude"]), r["id"]
    # the robustness column is notebook 08's, and the p-values are notebook 05's
    wide = pd.read_csv(out / "sensitivity.csv").set_index("id")
    for cid in wide.index:
        assert c.set_index("id").at[cid, "robust"] == ("yes" if wide.at[cid, "robust"] else "no"), cid
    assert len(c) >= 24 + 3 + 8 + 2 + 2 + 3 + 12 + 2 + 1 + 3
    assert "| claim |" in (out / "claims.md").read_text()
    perc = c[c["id"].str.endswith("posp-deficit-estimated")]
    assert list(perc["id"]) == [f"VI-{e}-posp-deficit-estimated" for e in ("type", "placement", "both")]


def test_perception_tables(quick_run):
    from sfo_repro.report import perception

    out, _ = quick_run
    seg = pd.read_csv(out / "perception_segmentation.csv")
    assert list(seg.columns) == list(perception.SEGMENTATION_COLUMNS)
    assert set(seg["env"]) == set(perception.SEGMENTATION_ENVS) and seg["mean_iou"].between(0, 1).all()
    ret = pd.read_csv(out / "perception_retrieval.csv")
    fresh = ret[ret["source"].str.startswith("fresh")].iloc[0]
    assert fresh["split"] == "held_out" and 0 <= fresh["top1"] <= fresh["top5"] <= 1
    pol = pd.read_csv(out / "perception_policies.csv")
    assert set(zip(pol["policy"], pol["perception"])) == {
        ("markov", "oracle"), ("cluster", "oracle"), ("cluster", "estimated"), ("cache", "estimated")}
    assert len(pol) == 4 * 4
    deficit = pd.read_csv(out / "perception_posp_deficit.csv")
    assert len(deficit) == 4 * 2 and set(deficit["answer"]) <= set(perception.DEFICIT_ANSWERS)
    ranking = pd.read_csv(out / "perception_physical.csv")
    assert sorted(ranking["policy"]) == sorted(perception.PHYSICAL_POLICIES) and list(ranking["rank"]) == [1, 2, 3, 4, 5]
    assert (ranking["mpph"].diff().dropna() <= 0).all()


def test_claims_runs_after_the_notebooks_it_reads():
    order = [nb.name for nb in NOTEBOOKS]
    # claims follows every notebook of the paper; only this package's own question (learned) comes after,
    # and it reads nothing claims writes
    assert order[-2:] == ["claims", "learned"] and order.index("perception") < order.index("claims")
    # and the file numbering says the same order, so a newcomer reads them in it
    files = [nb.file for nb in NOTEBOOKS]
    assert files == sorted(files)


def test_figures_are_pngs_of_sane_size(quick_run):
    out, _ = quick_run
    for spec in NOTEBOOKS:
        for name in spec.artefacts:
            if name.endswith(".png"):
                data = (out / name).read_bytes()
                assert data[:8] == PNG_MAGIC
                w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
                assert 300 <= w <= 6000 and 200 <= h <= 6000, (name, w, h)
                assert len(data) > 10_000
            if name.endswith(".pdf"):
                assert (out / name).read_bytes()[:5] == b"%PDF-"


def test_negative_trials_stops_with_clear_message(tmp_path):
    with pytest.raises(UserInputError) as err:
        reproduce(tmp_path, quick=True, only=["table2"], progress=False, extra_params={"n_trials": -1})
    assert "parameter 'n_trials': must be >= 1, got -1" in str(err.value)
    assert not (tmp_path / "table2.csv").exists()


def test_misspelt_parameter_stops_with_clear_message(tmp_path):
    with pytest.raises(UserInputError) as err:
        reproduce(tmp_path, only=["physical"], progress=False, extra_params={"n_resample": 500})
    assert "unknown parameter 'n_resample'" in str(err.value)
    assert not (tmp_path / "fig5_physical.csv").exists()


@pytest.mark.parametrize("spec", NOTEBOOKS, ids=lambda s: s.name)
def test_committed_notebook_is_stripped_and_parameterised(spec):
    nb = nbformat.read(notebooks_dir() / spec.file, as_version=4)
    assert nb.metadata["kernelspec"]["name"] == KERNEL_NAME
    assert nb.cells[0].cell_type == "markdown" and len(nb.cells[0].source) > 400
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    tagged = [i for i, c in enumerate(code) if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1
    params = code[tagged[0]].source.splitlines()
    assert any(line.startswith('out_dir: str = "paper_figures"') for line in params)
    assert all(":" in line.split("=")[0] and "#" in line for line in params if line.strip())  # annotated literals
    assert f'notebook_params.start("{spec.stem}"' in code[tagged[0] + 1].source  # the first library call validates them


def _parameter_cell(spec) -> list[tuple[str, str, object]]:
    """(name, annotation, literal value) of each line of the notebook's parameters cell, in order."""
    import ast

    nb = nbformat.read(notebooks_dir() / spec.file, as_version=4)
    cell = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    return [(node.target.id, ast.unparse(node.annotation), ast.literal_eval(node.value))
            for node in ast.parse(cell.source).body if isinstance(node, ast.AnnAssign)]


@pytest.mark.parametrize("spec", NOTEBOOKS, ids=lambda s: s.name)
def test_parameters_cell_is_the_declaration(spec):
    """A notebook's parameters cell is its row of notebook_params.PARAMETERS,
    in order: same names, the declared type, the full-scale value (which the
    declaration reads from experiments.PAPER and the paper's values)."""
    from sfo_repro.notebook_params import declared

    cell = _parameter_cell(spec)
    want = declared(spec.stem)
    assert [name for name, _, _ in cell] == [p.name for p in want]
    for (name, annotation, value), p in zip(cell, want):
        types = p.type if isinstance(p.type, tuple) else (p.type,)
        assert annotation in {t.__name__ for t in types}, (name, annotation)
        assert value == p.full, (name, value, p.full)
        p.check(value)  # the full value passes its own check
        if p.quick is not SAME:
            p.check(p.quick)


def test_declared_scales_are_the_experiment_plan_and_quick_is_smaller():
    from sfo_repro.experiments import PAPER
    from sfo_repro.notebook_params import full_values, quick_overrides

    assert full_values("02_table2_simulation")["n_trials"] == PAPER.table2_trials
    assert full_values("03_table3_circle_radius")["radii"] == list(PAPER.table3_radii)
    assert full_values("09_claims")["sensitivity_trials"] == PAPER.sensitivity_trials
    for spec in NOTEBOOKS:
        full = full_values(spec.stem)
        for name, value in quick_overrides(spec.stem).items():
            if isinstance(value, int) and name != "seed":
                assert value < full[name], (spec.file, name)  # quick is a smoke scale
    assert NOTEBOOKS[1].quick == quick_overrides("02_table2_simulation") and NOTEBOOKS[1].quick["n_trials"] == 4


def test_metric_definitions_are_written_once():
    """The definitions paragraph lives in metrics.py's docstring; notebooks render it."""
    from sfo_repro import metrics

    text = metrics.definitions_markdown()
    assert text.startswith("**Definitions**") and "**SFR** = E[M / r]" in text and "**MPPH**" in text
    first_line = text.splitlines()[0]
    for spec in NOTEBOOKS:
        nb = nbformat.read(notebooks_dir() / spec.file, as_version=4)
        markdown = "".join(c.source for c in nb.cells if c.cell_type == "markdown")
        assert first_line not in markdown, f"{spec.file} copies the definitions"


def test_a_full_run_drops_only_papermills_copies_of_notebooks_it_no_longer_has(tmp_path):
    """The executed copy of a renumbered notebook (papermill metadata) is stale;
    a current notebook's copy and a user's own notebook are kept."""
    import json

    from sfo_repro.reproduce import NOTEBOOKS, stale_executed_copies

    nb = tmp_path / "notebooks"
    nb.mkdir()
    executed = {"cells": [], "metadata": {"papermill": {"parameters": {}}}, "nbformat": 4, "nbformat_minor": 5}
    (nb / "08_claims.ipynb").write_text(json.dumps(executed))
    (nb / NOTEBOOKS[0].file).write_text(json.dumps(executed))
    (nb / "my_analysis.ipynb").write_text(json.dumps({"cells": [], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    (nb / "broken.ipynb").write_text("not json")
    assert stale_executed_copies(tmp_path) == [nb / "08_claims.ipynb"]


def _outputs(path):
    nb = nbformat.read(path, as_version=4)
    return nb, [(i, o) for i, c in enumerate(nb.cells) if c.cell_type == "code" for o in c.outputs]


def test_executed_notebooks_hold_no_warning_banner_or_error(quick_run):
    """Nothing on stderr (a warning, tqdm's IProgress notice, pybullet's banner, a progress bar), no error."""
    out, _ = quick_run
    for spec in NOTEBOOKS:
        _, outputs = _outputs(out / "notebooks" / spec.file)
        for i, o in outputs:
            assert o.output_type != "error", (spec.file, i, o.get("ename"), o.get("evalue"))
            assert not (o.output_type == "stream" and o.name == "stderr"), (spec.file, i, o.text[:300])
            text = o.get("text", "") + "".join(str(v) for v in o.get("data", {}).values())
            assert "Warning" not in text and "pybullet build time" not in text, (spec.file, i, text[:300])


def test_executed_notebooks_and_their_html_hold_no_path_of_the_checkout(quick_run):
    out, _ = quick_run
    root = str(REPO_ROOT.resolve())
    for spec in NOTEBOOKS:
        executed = out / "notebooks" / spec.file
        assert root not in executed.read_text(), spec.file
        assert root not in executed.with_suffix(".html").read_text(), spec.stem
        record = nbformat.read(executed, as_version=4).metadata["papermill"]
        assert record["input_path"] == f"notebooks/{spec.file}"


def test_a_repository_out_dir_is_passed_relative(tmp_path):
    from sfo_repro.reproduce import out_dir_parameter

    assert out_dir_parameter(REPO_ROOT / "paper_figures") == "paper_figures"
    assert out_dir_parameter(REPO_ROOT) == "."
    assert out_dir_parameter(tmp_path) == str(tmp_path)  # outside the checkout: as given


def _inline_pngs(path) -> list[bytes]:
    import base64

    _, outputs = _outputs(path)
    return [base64.b64decode(o.data["image/png"]) for _, o in outputs if "image/png" in o.get("data", {})]


def test_every_figure_is_inline_where_it_is_made(quick_run):
    """Each notebook that saves a figure shows it: the inline PNG is the saved file, byte for byte."""
    out, _ = quick_run
    for spec in NOTEBOOKS:
        pngs = [a for a in spec.artefacts if a.endswith(".png")]
        inline = _inline_pngs(out / "notebooks" / spec.file)
        assert len(inline) == len(pngs), (spec.file, len(inline), pngs)
        for name in pngs:
            assert (out / name).read_bytes() in inline, (spec.file, name)


def test_html_rendering_embeds_the_figures(quick_run):
    """The HTML stands alone: every figure is a base64 PNG that decodes (an HTML check in place of a browser)."""
    import base64
    import re

    out, manifest = quick_run
    listed = {a["path"] for a in manifest["artefacts"]}
    for spec in NOTEBOOKS:
        html = out / "notebooks" / f"{spec.stem}.html"
        assert f"notebooks/{spec.stem}.html" in listed
        text = html.read_text()
        assert text.lstrip().lower().startswith("<!doctype html") and "What this notebook found" in text
        images = [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', text)]
        assert all(img[:8] == PNG_MAGIC and len(img) > 10_000 for img in images), spec.stem
        for name in (a for a in spec.artefacts if a.endswith(".png")):
            assert (out / name).read_bytes() in images, (spec.stem, name)


def _generated_markdown(path) -> list[str]:
    _, outputs = _outputs(path)
    return [o.data["text/markdown"] for _, o in outputs if "text/markdown" in o.get("data", {})]


def test_every_notebook_ends_with_what_it_found_and_states_its_claims(quick_run):
    out, _ = quick_run
    by_name = {spec.name: spec for spec in NOTEBOOKS}
    for spec in NOTEBOOKS:
        generated = _generated_markdown(out / "notebooks" / spec.file)
        assert generated and generated[-1].startswith("## What this notebook found"), spec.file
    c = pd.read_csv(out / "claims.csv")
    # the sentence after each result names every claim it rests on, as 09 links it
    for name, prefix in (("table2", "II-"), ("table3", "III-"), ("physical", "VII-")):
        text = "\n".join(_generated_markdown(out / "notebooks" / by_name[name].file))
        for cid in c.loc[c["id"].str.startswith(prefix), "id"]:
            assert f"**{cid}**" in text, (name, cid)
    links = "\n".join(_generated_markdown(out / "notebooks" / by_name["claims"].file))
    import re

    targets = set(re.findall(r"\]\(([^)]+\.(?:ipynb|html))\)", links))
    assert targets and all((out / "notebooks" / t).exists() for t in targets), targets
    assert all(f"| {cid} |" in links for cid in c["id"])


def test_readme_links_every_html_rendering():
    readme = (REPO_ROOT / "README.md").read_text()
    for spec in NOTEBOOKS:
        assert f"(paper_figures/notebooks/{spec.stem}.html)" in readme, spec.stem


def test_papermills_record_is_made_relative_to_the_repository(tmp_path):
    from sfo_repro.reproduce import portable_record

    path = tmp_path / "x.ipynb"
    nb = nbformat.v4.new_notebook()
    nb.metadata["papermill"] = {"input_path": str(REPO_ROOT / "notebooks" / "x.ipynb"),
                                "output_path": str(REPO_ROOT / "paper_figures" / "notebooks" / "x.ipynb"),
                                "parameters": {"out_dir": "paper_figures"}}
    path.write_text(nbformat.writes(nb))
    portable_record(path)
    record = nbformat.read(path, as_version=4).metadata["papermill"]
    assert record == {"input_path": "notebooks/x.ipynb", "output_path": "paper_figures/notebooks/x.ipynb",
                      "parameters": {"out_dir": "paper_figures"}}


@pytest.mark.parametrize("spec", NOTEBOOKS, ids=lambda s: s.name)
def test_notebook_is_valid_for_its_declared_format(spec):
    """A cell an editor added with the fields of a newer minor format (cell ids in a 4.4 notebook) makes
    nbformat log an error in every run; the notebook must validate as it declares itself."""
    nb = nbformat.read(str(REPO_ROOT / "notebooks" / spec.file), as_version=nbformat.NO_CONVERT)
    nbformat.validate(nb)


@pytest.mark.parametrize("spec", NOTEBOOKS, ids=lambda s: s.name)
def test_committed_executed_notebook_names_no_machine_path(spec):
    """The executed copy in paper_figures/ records where it came from relative to the repository: papermill's
    record and parameters hold no absolute path, and no output names a home, work or temp folder."""
    import os
    import re

    path = REPO_ROOT / "paper_figures" / "notebooks" / spec.file
    nb = nbformat.read(str(path), as_version=nbformat.NO_CONVERT)
    record = nb.metadata.get("papermill", {})
    values = [record.get("input_path"), record.get("output_path"), *record.get("parameters", {}).values()]
    assert not [v for v in values if isinstance(v, str) and os.path.isabs(v)], spec.file
    text = path.read_text()
    assert str(REPO_ROOT.resolve()) not in text
    assert not re.search(r"(?<![\w.])/(?:work|home|root|tmp|Users|mnt)/", text), spec.file
