"""Object sets: ``sfo`` (1929 synthetic objects) and ``egad`` (100 EGAD-style
adversarial objects), generated deterministically, cached on disk, never
downloaded. See :mod:`sfo_repro.objects.model` for the record."""

from sfo_repro.objects.model import ObjectModel, ObjectSet

__all__ = ["ObjectModel", "ObjectSet"]
