"""Progress bars: one choice of bar for the terminal, JupyterLab and headless runs.

:func:`tqdm` is tqdm's bar with two decisions made once. Inside a Jupyter
kernel, ``tqdm.auto`` wants a widget bar and, when ipywidgets is not
installed, warns ``TqdmWarning: IProgress not found`` into the notebook;
here such a kernel gets tqdm's text bar instead (a kernel with ipywidgets
gets the widget bar). With the environment variable ``SFO_REPRO_PROGRESS=0``
every bar is off: ``sfo-repro reproduce`` sets it for the kernels it starts,
so an executed notebook holds no bar and nothing on stderr (the driver shows
its own bar over the notebooks).
"""

from __future__ import annotations

import importlib.util
import os
import sys

#: The environment variable that turns every bar off when it is "0".
ENV = "SFO_REPRO_PROGRESS"


def enabled() -> bool:
    """False when :data:`ENV` is "0"."""
    return os.environ.get(ENV, "1").strip() != "0"


def _in_kernel() -> bool:
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None and hasattr(ipython, "get_ipython") else None
    return shell is not None and "IPKernelApp" in getattr(shell, "config", {})


def bar_class():
    """The tqdm class for where this process runs (module docstring)."""
    if _in_kernel() and importlib.util.find_spec("ipywidgets") is None:
        from tqdm.std import tqdm
    else:
        from tqdm.auto import tqdm
    return tqdm


def tqdm(*args, **kwargs):
    """``tqdm(...)`` with the class of :func:`bar_class`, disabled when :func:`enabled` is False."""
    if not enabled():
        kwargs["disable"] = True
    return bar_class()(*args, **kwargs)
