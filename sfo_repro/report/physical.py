"""The physical-trial CSVs in ``data/physical/`` and the SIMULATED example.

Which files are analysed (pinned by ``tests/test_report.py``):

- every ``*.csv`` directly in the folder, except ``template.csv`` (the
  template's example rows are not trials) and names starting with ``.``
  (temporary files of an atomic copy);
- ``example_simulated.csv`` holds SIMULATED trials (the simulator's
  ``physical`` environment), shipped so the analysis runs before anyone adds
  a real trial. ``example="auto"`` (the default) analyses it only when it is
  the only data file: as soon as a lab adds its own CSV, the analysis shows
  only real trials. ``"include"`` / ``"exclude"`` force it either way. The
  figure's title says which.

All files are validated together (:func:`sfo_repro.attempt_log.load_logs`):
one invalid file stops the analysis with every ``FILE:LINE: column ...``
problem of every file, before anything is written. Trials are told apart by
(file, policy, trial); ``env`` is set to ``"physical"`` for all rows, so
Fig. 5 pools each policy's trials over the files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from sfo_repro import SIM_VERSION
from sfo_repro.errors import UserInputError
from sfo_repro.paths import EXAMPLE_MODES, physical_dir

#: The shipped SIMULATED example data set.
EXAMPLE_NAME = "example_simulated.csv"
#: The shipped template (not analysed).
TEMPLATE_NAME = "template.csv"


@dataclass(frozen=True)
class ExampleSettings:
    """How the SIMULATED example data set is made (the paper's physical
    protocol: 10 heaps per policy, five policies, T_pick = 12 s).

    env : the simulator's emulation of the paper's 12-SFO physical set.
    policies : the paper's five physical policies.
    n_trials : heaps per policy.
    note : written into every row's ``notes`` column, with the simulator
        version appended (``SIM_VERSION 4``), so a stale example is visible
        in the file and caught by a test.
    """

    env: str = "physical"
    policies: tuple[str, ...] = ("markov", "cluster", "cache", "circle", "swap")
    n_trials: int = 10
    note: str = "SIMULATED by sfo_repro (env 'physical'); not the paper's data and not a real robot"


EXAMPLE = ExampleSettings()


@dataclass(frozen=True)
class PhysicalFiles:
    """The files an analysis uses. ``files`` in name order; ``simulated``
    True when the SIMULATED example is among them."""

    directory: Path
    files: tuple[Path, ...]
    simulated: bool

    @property
    def label(self) -> str:
        names = ", ".join(f.name for f in self.files)
        return f"{names} (SIMULATED example data)" if self.simulated else names


def data_files(directory: str | os.PathLike | None = None) -> list[Path]:
    """Every CSV in ``directory`` (default ``data/physical/``) that holds
    trials: not the template, not hidden/temporary files; sorted by name."""
    d = Path(directory) if directory else physical_dir()
    if not d.is_dir():
        raise UserInputError(f"{d}: no such directory")
    return sorted(p for p in d.glob("*.csv")
                  if p.is_file() and p.name != TEMPLATE_NAME and not p.name.startswith("."))


def physical_files(directory: str | os.PathLike | None = None, example: str = "auto") -> PhysicalFiles:
    """The files to analyse (see the module docstring for ``example``)."""
    if example not in EXAMPLE_MODES:
        raise UserInputError(f"example must be one of {', '.join(EXAMPLE_MODES)}, got {example!r}")
    d = Path(directory) if directory else physical_dir()
    files = data_files(d)
    real = [f for f in files if f.name != EXAMPLE_NAME]
    ex = [f for f in files if f.name == EXAMPLE_NAME]
    if example == "include" or (example == "auto" and not real):
        chosen = real + ex
    else:
        chosen = real
    if not chosen:
        raise UserInputError(f"{d}: no physical trial CSVs to analyse (add one with 'sfo-repro physical add FILE')")
    chosen = sorted(chosen, key=lambda p: p.name)
    return PhysicalFiles(d, tuple(chosen), any(f.name == EXAMPLE_NAME for f in chosen))


def load_physical(directory: str | os.PathLike | None = None, example: str = "auto") -> tuple[pd.DataFrame, PhysicalFiles]:
    """(validated attempt log of the chosen files, which files).

    Raises :class:`~sfo_repro.errors.LogFormatError` listing every problem
    of every file when any is invalid. ``env`` is ``"physical"`` on every row
    (the ``source`` column keeps the file).
    """
    from sfo_repro.attempt_log import load_logs

    chosen = physical_files(directory, example)
    log = load_logs(list(chosen.files))
    return log.assign(env="physical"), chosen


def make_example_physical_csv(path: str | os.PathLike, seed: int = 0, *, workers: int = 1,
                              settings: ExampleSettings = EXAMPLE, progress: bool = True) -> Path:
    """Write the SIMULATED example data set: ``settings.n_trials`` heaps of each
    of ``settings.policies`` in the simulator's ``physical`` environment,
    exported with the attempt-log columns (core, physical and simulated ones;
    ``notes`` says SIMULATED on every row). Refuses to overwrite ``path``.
    The run is the cached :func:`sfo_repro.experiments.simulate` run of that
    config, so the file is reproducible from ``seed``.
    """
    from sfo_repro.attempt_log import COLUMNS, read_attempt_log
    from sfo_repro.experiments import Execution, simulate

    path = Path(path)
    if path.exists():
        raise UserInputError(f"{path} already exists; not overwriting it")
    log = simulate(settings.env, settings.policies, settings.n_trials,
                   Execution(seed=seed, workers=workers, progress=progress))
    log = log.assign(notes=f"{settings.note}; SIM_VERSION {SIM_VERSION}")
    cols = [c.name for c in COLUMNS if c.name in log.columns]
    out = log[cols].copy()
    # 1/0, and empty on the attempt-0 row of a trial with no attempts
    out["success"] = ["" if a == 0 else str(int(bool(v))) for a, v in zip(out["attempt"], out["success"])]
    out.loc[out["success"] == "1", "failure_mode"] = None
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        out.to_csv(tmp, index=False, float_format="%.6g")
        read_attempt_log(tmp)  # the example must pass the users' validator
        os.link(tmp, path)  # fails if path appeared meanwhile: never overwrite
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
