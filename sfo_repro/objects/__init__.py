"""Object sets: ``sfo`` (1929 synthetic objects), ``egad`` (100 objects made
with EGAD's method, rebuilt from shipped CPPN genomes) and ``egad_prisms``
(the earlier EGAD-style prism unions), generated deterministically, cached
on disk, never downloaded. See :mod:`sfo_repro.objects.model` for the record and
:mod:`sfo_repro.objects.sets` for loading, caching and hashing.

The names below load lazily (PEP 562): importing one submodule, such as
:mod:`sfo_repro.objects.model` from the simulator, loads no generator."""

from __future__ import annotations

import importlib

_LAZY = {"ObjectModel": "model", "ObjectSet": "model", "make_object": "model",
         "load_object_set": "sets", "GENERATOR_VERSION": "sets", "SET_NAMES": "sets"}

__all__ = list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"sfo_repro.objects.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'sfo_repro.objects' has no attribute {name!r}")
