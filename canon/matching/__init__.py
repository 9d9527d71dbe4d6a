"""Matching: embed two shapes and read the map between them.

:mod:`.api` (load a model, embed, match: the public ``canon.match``), :mod:`.neighbors` (the
search in embedding space: nearest neighbours, CSLS), :mod:`.refine` (ZoomOut refinement),
:mod:`.units` (unit-free copies of a model). Imports nothing here, so that the torch-free
``canon match`` path loads only what it uses."""
