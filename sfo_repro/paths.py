"""Every path the package uses, rooted at the repository (or overridden by
environment variables), so that notebooks and commands run from any working
directory."""

from __future__ import annotations

import os
from pathlib import Path

#: The repository root (the folder holding ``pyproject.toml``).
REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir() -> Path:
    """``data/``: shipped inputs (Table I annotations, physical trial CSVs)."""
    return REPO_ROOT / "data"


def physical_dir() -> Path:
    """``data/physical/``: physical trial logs, one CSV per file."""
    return data_dir() / "physical"


def notebooks_dir() -> Path:
    return REPO_ROOT / "notebooks"


def figures_dir() -> Path:
    """``paper_figures/``: the committed artefacts of a full-scale run."""
    return REPO_ROOT / "paper_figures"


def cache_dir() -> Path:
    """Generated object sets and cached simulation runs.

    ``$SFO_REPRO_CACHE`` if set, else ``<repo>/.cache`` (git-ignored). Created on
    first use.
    """
    root = Path(os.environ.get("SFO_REPRO_CACHE", REPO_ROOT / ".cache"))
    root.mkdir(parents=True, exist_ok=True)
    return root
