"""A lab's attempt log as the learned policy's training data: the learned
columns of :mod:`sfo_repro.attempt_log` (validator, :func:`learned_inputs`)
and ``sfo-repro train-learned --from-csv``. Tiny synthetic logs with small
``.npy`` depth images in ``tmp_path``; nothing is simulated."""

from pathlib import Path

import numpy as np
import pytest

from sfo_repro.attempt_log import (LEARNED_REQUIRED, learned_grippers, learned_inputs, load_logs, read_attempt_log,
                                   template_csv, validate_files)
from sfo_repro.cli import main
from sfo_repro.errors import UserInputError
from sfo_repro.policies.learned import POOLED, grasp_features, load_model, logit

H, W = 40, 50
HEADER = ("policy,trial,attempt,success,gripper,depth_image,grasp_row,grasp_col,grasp_depth_m,grasp_angle_rad,"
          "approach_angle_rad,grasp_width_m,quality")
NEED = ", ".join(LEARNED_REQUIRED)


def _flat() -> np.ndarray:
    """A flat 0.5 m image with missing pixels of both kinds (NaN and 0)."""
    d = np.full((H, W), 0.5, np.float32)
    d[3:6, 10:30] = np.nan
    d[20:24, 20:26] = 0.0
    return d


def _box() -> np.ndarray:
    """A 0.04 m box on a floor that falls away to the right (not symmetric)."""
    d = (0.5 + 0.001 * np.arange(W)[None, :] * np.ones((H, 1))).astype(np.float64)
    d[12:28, 15:35] = 0.46
    d[0, 0] = np.nan
    return d


def _lab(tmp_path: Path, *, env: bool = False) -> Path:
    """Two heaps of markov: four attempts with images, one without, and a heap
    with no attempts. Images in tmp_path/img/, paths relative to the CSV."""
    (tmp_path / "img").mkdir()
    np.save(tmp_path / "img" / "a.npy", _flat())
    np.save(tmp_path / "img" / "b.npy", _box())
    rows = [
        "markov,h01,1,0,suction,img/a.npy,20,25,0.45,,,,0.8",
        "markov,h01,2,1,jaw,img/b.npy,19.5,24.25,0.46,0.3,0.1,0.04,0.6",
        "markov,h01,3,1,suction,,,,,,,,",  # no image: analysed, not trained on
        "markov,h02,1,0,jaw,img/b.npy,10,40,0.5,-1.2,0,0.03,0.9",
        "markov,h02,2,1,suction,img/a.npy,35,5,0.5,0,0.2,,0.05",
        "markov,h03,0,,,,,,,,,,",
    ]
    text = HEADER + "\n" + "\n".join(rows) + "\n"
    if env:
        lines = text.splitlines()
        text = "\n".join([lines[0] + ",env"] + [line + ",physical" for line in lines[1:]]) + "\n"
    path = tmp_path / "lab.csv"
    path.write_text(text)
    return path


def test_lab_log_validates_and_gives_the_trainers_arrays(tmp_path):
    path = _lab(tmp_path, env=True)
    assert validate_files([path]) == []
    log = load_logs([path])
    grippers, where = learned_grippers(log, ("suction", "jaw"))
    assert (grippers, where) == (("suction", "jaw"), "env")
    exp = learned_inputs(log, None, grippers)
    F = POOLED * POOLED + 4 + 2
    assert exp["X"].shape == (4, F) and exp["U"].shape == (4, POOLED * POOLED)
    assert exp["trial"].tolist() == [0, 0, 1, 1]
    assert exp["reward"].tolist() == [0.0, 1.0, 0.0, 1.0]
    assert exp["gripper"].tolist() == [0, 1, 1, 0]
    np.testing.assert_array_equal(exp["X"][:, -2:], [[1, 0], [0, 1], [0, 1], [1, 0]])
    q = np.array([0.8, 0.6, 0.9, 0.05])
    np.testing.assert_array_equal(exp["logit_q"], logit(q))
    np.testing.assert_array_equal(exp["X"][:, POOLED * POOLED], logit(q))
    # scalars: grasp depth, approach angle, width (empty = 0)
    np.testing.assert_array_equal(exp["X"][:, POOLED * POOLED + 1:POOLED * POOLED + 4],
                                  [[0.45, 0, 0], [0.46, 0.1, 0.04], [0.5, 0, 0.03], [0.5, 0.2, 0]])
    # the flat image: every missing pixel (NaN or 0) reads as its largest depth, 0.5 m,
    # so the crop is (0.5 - 0.45) / 0.05 = 1 unit everywhere, and the look-alike vector is flat (zero)
    np.testing.assert_allclose(exp["X"][0, :POOLED * POOLED], 1.0, atol=1e-12)
    assert not exp["U"][0].any()
    # the box image: the same features as grasp_features called directly
    box = _box()
    x, u = grasp_features(box, float(np.nanmax(box)), (19.5, 24.25), 0.3, 0.46, quality=0.6, approach_angle=0.1,
                          width=0.04, gripper=1, n_grippers=2)
    np.testing.assert_array_equal(exp["X"][1], x)
    np.testing.assert_array_equal(exp["U"][1], u)
    x3, _ = grasp_features(box, float(np.nanmax(box)), (10.0, 40.0), -1.2, 0.5, quality=0.9, approach_angle=0.0,
                           width=0.03, gripper=1, n_grippers=2)
    np.testing.assert_array_equal(exp["X"][2], x3)
    assert not np.array_equal(exp["X"][1, :POOLED * POOLED], exp["X"][2, :POOLED * POOLED])


def test_grippers_outside_the_environment_come_from_the_log(tmp_path):
    path = _lab(tmp_path)
    path.write_text(path.read_text().replace(",suction,", ",cup,").replace(",jaw,", ",fingers,"))
    log = load_logs([path])
    assert learned_grippers(log, ("suction", "jaw")) == (("cup", "fingers"), "log")
    with pytest.raises(UserInputError, match="gripper\\(s\\) cup, fingers of the log are not among"):
        learned_inputs(log, None, ("suction", "jaw"))


def test_a_log_without_the_group_cannot_train(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(template_csv())
    assert validate_files([path]) == []  # the template's learned columns are empty
    with pytest.raises(UserInputError, match="none of the log's 4 attempts gives the learned columns"):
        learned_inputs(read_attempt_log(path), tmp_path, ("suction", "jaw"))


def test_an_image_without_valid_depth_is_refused_when_read(tmp_path):
    path = _lab(tmp_path)
    np.save(tmp_path / "img" / "a.npy", np.zeros((H, W)))
    with pytest.raises(UserInputError, match="a.npy: the depth image holds no valid depth"):
        learned_inputs(load_logs([path]), None, ("suction", "jaw"))


# -- each rule of the validator, with its exact problem line -------------------

def _one(tmp_path: Path, row: str, header: str = HEADER) -> list[str]:
    (tmp_path / "img").mkdir(exist_ok=True)
    np.save(tmp_path / "img" / "a.npy", _flat())
    path = tmp_path / "x.csv"
    path.write_text(header + "\n" + row + "\n")
    return validate_files([path])


def test_rule_all_or_nothing(tmp_path):
    f = tmp_path / "x.csv"
    assert _one(tmp_path, "markov,0,1,0,suction,img/a.npy,20,25,,,,,") == [
        f"{f}:2: column 'grasp_depth_m': empty, but the row gives depth_image, grasp_row, grasp_col: "
        f"a row with the learned columns needs {NEED} (got '')",
        f"{f}:2: column 'quality': empty, but the row gives depth_image, grasp_row, grasp_col: "
        f"a row with the learned columns needs {NEED} (got '')"]
    # a grasp without its image
    assert _one(tmp_path, "markov,0,1,0,jaw,,20,25,0.4,,,,0.5") == [
        f"{f}:2: column 'depth_image': empty, but the row gives grasp_row, grasp_col, grasp_depth_m: "
        f"a row with the learned columns needs {NEED} (got '')"]
    assert _one(tmp_path, "markov,0,1,0,,img/a.npy,20,25,0.4,,,,0.5") == [
        f"{f}:2: column 'gripper': empty, but the row gives depth_image, grasp_row, grasp_col, grasp_depth_m: "
        f"a row with the learned columns needs {NEED} (got '')"]


def test_rule_a_header_without_a_required_column(tmp_path):
    header = "policy,trial,attempt,success,gripper,depth_image,grasp_row,grasp_col,grasp_depth_m"
    f = tmp_path / "x.csv"
    assert _one(tmp_path, "markov,0,1,0,suction,img/a.npy,20,25,0.4", header) == [
        f"{f}:1: column 'quality': missing from the header, but rows give the learned columns (first on line 2), "
        f"and each such row needs {NEED} (got '{header}')"]


def test_rule_quality_alone_is_not_the_group(tmp_path):
    # the simulator writes quality on every attempt, images or not, and not always within [0, 1]
    assert _one(tmp_path, "markov,0,1,0,suction,,,,,,,,1.5") == []


def test_rule_quality_and_angles_in_range(tmp_path):
    f = tmp_path / "x.csv"
    assert _one(tmp_path, "markov,0,1,0,suction,img/a.npy,20,25,0.4,0,2.0,,1.2") == [
        f"{f}:2: column 'approach_angle_rad': must be between 0 and pi/2 (1.5708) radians (got '2.0')",
        f"{f}:2: column 'quality': must be between 0 and 1 on a row with the learned columns "
        "(the planner's predicted success probability) (got '1.2')"]
    assert _one(tmp_path, "markov,0,1,0,jaw,img/a.npy,20,25,0,0,-0.1,-0.01,0.5") == [
        f"{f}:2: column 'grasp_depth_m': must be > 0 (got '0')",
        f"{f}:2: column 'approach_angle_rad': must be >= 0 (got '-0.1')",
        f"{f}:2: column 'grasp_width_m': must be >= 0 (got '-0.01')"]


def test_rule_not_on_an_attempt_0_row(tmp_path):
    f = tmp_path / "x.csv"
    assert _one(tmp_path, "markov,0,0,,,img/a.npy,,,,,,,") == [
        f"{f}:2: column 'depth_image': set on an attempt-0 row (a trial with no attempts has no grasp); "
        "leave it empty (got 'img/a.npy')"]


def test_rule_the_grasp_centre_inside_the_image(tmp_path):
    f = tmp_path / "x.csv"
    assert _one(tmp_path, f"markov,0,1,0,suction,img/a.npy,{H - 1},{W - 1},0.4,,,,0.5") == []
    assert _one(tmp_path, f"markov,0,1,0,suction,img/a.npy,{H - 0.5},-0.25,0.4,,,,0.5") == [
        f"{f}:2: column 'grasp_row': the grasp centre lies outside the depth image (rows 0 to {H - 1} of a.npy, "
        f"{H} x {W}) (got '{H - 0.5}')",
        f"{f}:2: column 'grasp_col': the grasp centre lies outside the depth image (columns 0 to {W - 1} of a.npy, "
        f"{H} x {W}) (got '-0.25')"]


def test_rule_the_image_file(tmp_path):
    f = tmp_path / "x.csv"
    img = tmp_path / "img"
    row = "markov,0,1,0,suction,img/{},20,25,0.4,,,,0.5"
    assert _one(tmp_path, row.format("none.npy")) == [
        f"{f}:2: column 'depth_image': no such file: {img / 'none.npy'} (got 'img/none.npy')"]
    img.mkdir(exist_ok=True)
    np.save(img / "ints.npy", np.ones((H, W), np.int64))
    np.save(img / "cube.npy", np.ones((2, H, W)))
    np.save(img / "objects.npy", np.array([None, 1.0], dtype=object), allow_pickle=True)
    np.savez(img / "z.npz", depth=np.ones((H, W)))
    (img / "text.npy").write_text("not an array")
    assert _one(tmp_path, row.format("ints.npy")) == [
        f"{f}:2: column 'depth_image': {img / 'ints.npy'} must hold a non-empty 2-D float array (H x W, metres), "
        f"not a {H}x{W} int64 array (got 'img/ints.npy')"]
    assert _one(tmp_path, row.format("cube.npy")) == [
        f"{f}:2: column 'depth_image': {img / 'cube.npy'} must hold a non-empty 2-D float array (H x W, metres), "
        f"not a 2x{H}x{W} float64 array (got 'img/cube.npy')"]
    assert _one(tmp_path, row.format("z.npz")) == [
        f"{f}:2: column 'depth_image': {img / 'z.npz'} is a .npz archive; save one array with numpy.save "
        "(got 'img/z.npz')"]
    for name in ("objects.npy", "text.npy"):  # a pickled array is never loaded
        (problem,) = _one(tmp_path, row.format(name))
        assert problem.startswith(f"{f}:2: column 'depth_image': {img / name} is not a NumPy .npy array (ValueError: ")
        assert problem.endswith(f"(got 'img/{name}')")


def test_every_row_is_reported_and_an_image_is_opened_once(tmp_path, monkeypatch):
    import sfo_repro.attempt_log as attempt_log

    opened = []
    real = attempt_log._depth_image_shape
    monkeypatch.setattr(attempt_log, "_depth_image_shape", lambda p: opened.append(p) or real(p))
    path = _lab(tmp_path)
    path.write_text(path.read_text().replace("img/b.npy", "img/gone.npy"))
    problems = validate_files([path])
    assert [p.split(": column")[0] for p in problems] == [f"{path}:3", f"{path}:5"]
    assert sorted(p.name for p in opened) == ["a.npy", "gone.npy"]


def test_physical_add_checks_the_images_from_the_destination(tmp_path, capsys):
    (tmp_path / "lab").mkdir()
    src = _lab(tmp_path / "lab")
    dest = tmp_path / "physical"
    assert main(["physical", "--dir", str(dest), "add", str(src)]) == 1
    err = capsys.readouterr().err
    assert f"{dest / 'img' / 'a.npy'}" in err and "copy the images there first" in err
    assert not dest.exists() or not any(dest.iterdir())
    import shutil

    shutil.copytree(src.parent / "img", dest / "img")
    assert main(["physical", "--dir", str(dest), "add", str(src)]) == 0
    assert (dest / "lab.csv").read_bytes() == src.read_bytes()
    assert validate_files([dest / "lab.csv"]) == []


# -- sfo-repro train-learned --from-csv -----------------------------------------

def test_train_from_csv_writes_out_and_refuses_to_overwrite(tmp_path, capsys):
    src = _lab(tmp_path)  # no env column
    out = tmp_path / "w"
    argv = ["train-learned", "--from-csv", str(src), "--env", "physical", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert "physical from 1 file(s): 4 attempts with images on 2 heaps (1 attempts without images skipped" in said
    assert "grippers suction, jaw (the physical environment's)" in said
    model = load_model(out / "physical")
    r = model.record
    assert (r["env"], r["grippers"], r["grippers_from"], r["source"]) == ("physical", ["suction", "jaw"], "env", "csv")
    assert (r["samples"], r["successes"], r["heaps"], r["attempts_without_images"]) == (4, 2, 2, 1)
    assert [f["name"] for f in r["csv_files"]] == ["lab.csv"]
    assert r["features"] == POOLED * POOLED + 4 + 2
    exp = learned_inputs(load_logs([src]), None, ("suction", "jaw"))
    assert model.offset(exp["X"]).shape == (4,)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(argv) == 2
    assert "exists (use --force to overwrite)" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # the same data train the same weights (one machine, one thread)
    assert main(argv + ["--force"]) == 0
    assert load_model(out / "physical").digest == model.digest


def test_train_from_a_folder_reads_its_csvs(tmp_path, capsys):
    d = tmp_path / "lab"
    d.mkdir()
    _lab(d, env=True)
    (d / "template.csv").write_text(template_csv())  # the template is never read
    (d / "other.csv").write_text("policy,trial,attempt,success\nswap,0,1,1\n")  # no images: skipped
    out = tmp_path / "w"
    assert main(["train-learned", "--from-csv", str(d), "--env", "physical", "--out", str(out), "--quiet"]) == 0
    r = load_model(out / "physical").record
    assert [f["name"] for f in r["csv_files"]] == ["lab.csv", "other.csv"]
    assert (r["samples"], r["heaps"], r["attempts_without_images"]) == (4, 2, 2)


@pytest.mark.parametrize("extra, message", [
    ([], "--from-csv needs --out FOLDER"),
    (["--out", "{shipped}"], "is the shipped weights' folder"),
    (["--out", "{tmp}/w", "--env", "physical,egad"], "--from-csv needs exactly one --env"),
    (["--out", "{tmp}/w", "--heaps", "3"], "--heaps counts simulated training heaps"),
])
def test_train_from_csv_refuses(tmp_path, capsys, extra, message):
    from sfo_repro.policies.learned import shipped_dir

    src = _lab(tmp_path)
    argv = ["train-learned", "--from-csv", str(src)]
    if "--env" not in extra:
        argv += ["--env", "physical"]
    argv += [a.format(shipped=shipped_dir(), tmp=tmp_path) for a in extra]
    before = sorted(p.name for p in shipped_dir().iterdir()) if shipped_dir().is_dir() else []
    assert main(argv + ["--quiet"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
    assert (sorted(p.name for p in shipped_dir().iterdir()) if shipped_dir().is_dir() else []) == before
