"""Writing artefacts with a provenance record, and validating notebook
parameters.

Every table and figure is written through :func:`save_table` or
:func:`save_figure`; each writes its files atomically and, beside them,
``<stem>.provenance.json`` with the parameters, the git commit, package
versions, the machine (:func:`machine`), the seed and how long the
producing notebook had run. Paths among the parameters are recorded
relative to the repository (:func:`portable_params`): a committed record
never holds a path of the machine that made it.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from sfo_repro import SIM_VERSION, __version__
from sfo_repro.errors import UserInputError
from sfo_repro.paths import REPO_ROOT, atomic_write_text, writable_dir

_PACKAGES = ("numpy", "scipy", "pandas", "pybullet", "trimesh", "statsmodels", "matplotlib", "seaborn", "papermill", "torch",
             "numba")


def git_commit() -> dict:
    """{"commit": sha or None, "dirty": bool or None} of the repository.

    ``dirty`` says whether tracked files other than ``paper_figures/`` differ
    from the commit: a reproduction rewrites the committed artefacts as it
    goes, and that must not make the code that produced them look modified."""
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)paper_figures"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return {"commit": None, "dirty": None}
        return {"commit": sha.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str | None]:
    out = {"python": platform.python_version(), "sfo_repro": __version__, "sim_version": SIM_VERSION}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict:
    """What computed the numbers, beyond package versions.

    cpu : the processor's model name (``/proc/cpuinfo``; ``platform.processor()``
        elsewhere). numpy_simd : the SIMD targets numpy dispatches to on this
        machine (its baseline plus the dispatched ones found and not disabled
        by ``NPY_DISABLE_CPU_FEATURES``). numba_cpu : the CPU numba compiles
        the planner kernels for (``NUMBA_CPU_NAME``, or the host's).
    Tables computed on machines with other SIMD targets agree within chance,
    not bit for bit (environment.md, "Same science on any machine").
    """
    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
        simd = list(__cpu_baseline__) + [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    except ImportError:  # another numpy layout: record what is public
        simd = None
    try:
        import numba

        numba_cpu = os.environ.get("NUMBA_CPU_NAME") or numba.config.CPU_NAME or "host"
        numba_version = numba.__version__
    except ImportError:
        numba_cpu = numba_version = None
    return {"cpu": _cpu_model(), "machine": platform.machine(), "numpy": np.__version__, "numpy_simd": simd,
            "npy_disable_cpu_features": os.environ.get("NPY_DISABLE_CPU_FEATURES") or None,
            "numba": numba_version, "numba_cpu": numba_cpu}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: Keys of an artefact's provenance record that ``extra`` may not replace.
_RECORD_KEYS = frozenset({"artefact", "files", "notebook", "parameters", "seed", "git", "versions", "machine",
                          "seconds_since_notebook_start", "written_at", "full_scale"})


def portable_params(params: dict) -> dict:
    """``params`` with every absolute path under the repository made relative
    to it, and any other absolute path reduced to its last component (in
    nested lists and dicts too)."""
    return {key: _portable(value) for key, value in params.items()}


def _portable(value):
    if isinstance(value, dict):
        return portable_params(value)
    if isinstance(value, (list, tuple)):
        return [_portable(v) for v in value]
    if isinstance(value, (str, os.PathLike)) and os.path.isabs(value):
        path = Path(value).resolve()
        try:
            return path.relative_to(REPO_ROOT.resolve()).as_posix() or "."
        except ValueError:
            return path.name
    return value


# ----------------------------------------------------------- parameters


@dataclass(frozen=True)
class Param:
    """One notebook parameter: its type and allowed range or choices."""

    name: str
    type: type | tuple[type, ...]
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None
    optional: bool = False

    def check(self, value: Any) -> None:
        if value is None and self.optional:
            return
        types = self.type if isinstance(self.type, tuple) else (self.type,)
        if isinstance(value, bool) and bool not in types:
            ok = False
        else:
            ok = isinstance(value, types)
        if not ok:
            want = " or ".join(t.__name__ for t in types)
            raise UserInputError(f"parameter {self.name!r}: expected {want}, got {type(value).__name__} {value!r}")
        if self.choices is not None and value not in self.choices:
            raise UserInputError(f"parameter {self.name!r}: must be one of {list(self.choices)}, got {value!r}")
        if self.minimum is not None and value < self.minimum:
            raise UserInputError(f"parameter {self.name!r}: must be >= {self.minimum}, got {value!r}")
        if self.maximum is not None and value > self.maximum:
            raise UserInputError(f"parameter {self.name!r}: must be <= {self.maximum}, got {value!r}")


class Saved(list):
    """The files one artefact was written to (absolute ``Path`` s, a list).

    A notebook shows it by the files' names, never by a path of the machine
    that ran it, and a saved figure as its PNG, inline: the cell that saves a
    figure is where the reader sees it, pixel for pixel the committed file."""

    def __repr__(self) -> str:
        return "saved: " + ", ".join(Path(p).name for p in self)

    def _repr_pretty_(self, printer, cycle) -> None:
        printer.text(repr(self))

    def _repr_png_(self) -> bytes | None:
        png = next((Path(p) for p in self if Path(p).suffix == ".png"), None)
        return png.read_bytes() if png is not None and png.exists() else None


@dataclass
class Artefacts:
    """The context a notebook opens with its first library call: validated
    parameters, the output folder, and the clock for provenance."""

    notebook: str
    params: dict
    out_dir: Path
    started: float = field(default_factory=time.time)
    written: list[str] = field(default_factory=list)
    #: the parameters are the notebook's full-scale ones (:func:`sfo_repro.notebook_params.start`):
    #: its artefacts are then written only from a clean tree (:meth:`check_clean`)
    full_scale: bool = False

    def check_clean(self, stem: str) -> dict:
        """The git record for an artefact about to be written; a full-scale
        artefact from a tree whose tracked files (outside ``paper_figures/``)
        differ from the commit is refused (:class:`UserInputError`): a
        number one cites must name the code that produced it. Outside a git
        checkout the record says so (commit None) and nothing is refused."""
        record = git_commit()
        if self.full_scale and record["dirty"]:
            raise UserInputError(
                f"{self.notebook}: refusing to write the full-scale artefact {stem!r} from a modified tree "
                f"(commit {record['commit']}; `git status` lists the changes): commit them first, or run at "
                "--quick scale")
        return record

    def _provenance(self, stem: str, files: list[str], extra: dict | None, git: dict | None = None) -> dict:
        clash = set(extra or {}) & _RECORD_KEYS
        if clash:
            raise ValueError(f"extra provenance keys {sorted(clash)} would replace the record's own")
        return {
            "artefact": stem, "files": files, "notebook": self.notebook, "parameters": portable_params(self.params),
            "full_scale": self.full_scale,
            "seed": self.params.get("seed"), "git": git or git_commit(), "versions": package_versions(),
            "machine": machine(),
            "seconds_since_notebook_start": round(time.time() - self.started, 2),
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **portable_params(extra or {}),
        }

    def _finish(self, stem: str, files: list[str], extra: dict | None, git: dict | None = None) -> Saved:
        record = self._provenance(stem, files, extra, git)
        atomic_write_text(self.out_dir / f"{stem}.provenance.json", json.dumps(record, indent=1, default=str) + "\n")
        self.written.extend(files)
        return Saved(self.out_dir / f for f in files)

    def save_table(self, df, stem: str, *, formats=("csv", "md", "tex"), extra: dict | None = None, float_format="%.3f") -> Saved:
        """Write ``df`` as ``stem.csv`` / ``.md`` / ``.tex`` (+ provenance)."""
        git = self.check_clean(stem)
        files = []
        for fmt in formats:
            if fmt == "csv":
                text = df.to_csv(index=False)
            elif fmt == "md":
                text = _markdown(df, float_format)
            elif fmt == "tex":
                text = df.to_latex(index=False, float_format=lambda v: float_format % v, na_rep="--")
            else:
                raise ValueError(fmt)
            atomic_write_text(self.out_dir / f"{stem}.{fmt}", text)
            files.append(f"{stem}.{fmt}")
        return self._finish(stem, files, extra, git)

    def save_figure(self, fig, stem: str, *, extra: dict | None = None) -> Saved:
        """Write a matplotlib Figure as ``stem.png`` (150 dpi) and ``stem.pdf``; a
        notebook displays the returned :class:`Saved` as the PNG."""
        git = self.check_clean(stem)
        files = []
        for fmt in ("png", "pdf"):
            path = self.out_dir / f"{stem}.{fmt}"
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            fig.savefig(tmp, format=fmt, dpi=150, bbox_inches="tight", metadata={"CreationDate": None} if fmt == "pdf" else None)
            os.replace(tmp, path)
            files.append(path.name)
        import matplotlib.pyplot as plt

        plt.close(fig)
        return self._finish(stem, files, extra, git)

    def record(self, stem: str, files: list[str], *, git: dict | None = None, extra: dict | None = None) -> Saved:
        """The provenance record of ``files`` (names in :attr:`out_dir`) that
        other code wrote, as the ``save_*`` methods write theirs. ``git`` :
        the record :meth:`check_clean` gave before they were written (taken
        now when None)."""
        return self._finish(stem, list(files), extra, git or self.check_clean(stem))

    def save_json(self, obj, stem: str, *, extra: dict | None = None) -> Saved:
        git = self.check_clean(stem)
        atomic_write_text(self.out_dir / f"{stem}.json", json.dumps(obj, indent=1, default=str) + "\n")
        return self._finish(stem, [f"{stem}.json"], extra, git)


def artefact_git(out_dir: Path, filename: str) -> dict:
    """The git record (commit, dirty) of the provenance file beside an
    artefact (``<stem>.provenance.json``; an executed notebook copy has none:
    {"commit": None, "dirty": None})."""
    stem = Path(filename).name.split(".", 1)[0]
    path = Path(out_dir) / f"{stem}.provenance.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"commit": None, "dirty": None}
    git = record.get("git") or {}
    return {"commit": git.get("commit"), "dirty": git.get("dirty"), "full_scale": record.get("full_scale")}


def start(notebook: str, schema: dict[str, Param] | None = None, *, full_scale: bool = False,
          **params) -> Artefacts:
    """Validate a notebook's parameters and open its output folder.

    ``schema`` : the parameters the notebook accepts, by name (the shipped
    notebooks' come from :mod:`sfo_repro.notebook_params`, whose ``start``
    calls this one; a notebook of your own passes its own). ``out_dir`` is
    always accepted and required. A parameter not in the schema is refused
    (papermill only *warns* about a misspelt parameter, so this is where it
    stops). ``full_scale`` : the artefacts are full-scale ones, written only
    from a clean tree (:meth:`Artefacts.check_clean`).
    """
    known = {"out_dir": Param("out_dir", str), **(schema or {})}
    for name, value in params.items():
        if name not in known:
            raise UserInputError(f"notebook {notebook}: unknown parameter {name!r} (known: {', '.join(sorted(known))})")
        known[name].check(value)
    out = params.get("out_dir")
    if out is None:
        raise UserInputError(f"notebook {notebook}: parameter 'out_dir' is required")
    out_dir = Path(out)
    if not out_dir.is_absolute():
        out_dir = REPO_ROOT / out_dir
    writable_dir(out_dir)
    return Artefacts(notebook, dict(params), out_dir, full_scale=full_scale)


def _markdown(df, float_format: str) -> str:
    def cell(v):
        if isinstance(v, float):
            return "" if v != v else float_format % v
        return str(v)

    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"
