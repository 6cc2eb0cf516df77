"""Studies: everything that runs the simulator to make an input the package ships.

Each sits above the packages whose inputs it makes (the layer test,
``tests/test_layers.py``), is re-runnable from scratch, seeded, on root seeds
that no evaluation uses, and is an ``sfo-repro`` sub-command:

- :mod:`~sfo_repro.studies.calibrate`: the planner's probability scale
  (``sfo_repro/planner/calibration.json``), ``sfo-repro calibrate-planner``.
- :mod:`~sfo_repro.studies.select_set`: the physical emulation's 12 objects
  (``sfo_repro/objects/physical_set.json``), ``sfo-repro select-set``.
- :mod:`~sfo_repro.studies.train_embedding`: the cache policy's depth-crop
  embedding (``sfo_repro/weights/``), ``sfo-repro train-embedding``.
- :mod:`~sfo_repro.studies.gqcnn_labels` and :mod:`~sfo_repro.studies.train_gqcnn`:
  the grasp-quality network (not the default ranking; ``sfo_repro/weights/gqcnn.*``),
  ``sfo-repro train-gqcnn``.
"""
