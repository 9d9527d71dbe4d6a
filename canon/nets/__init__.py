"""The networks: the DiffusionNet backbone (:mod:`canon.nets.diffusionnet`)."""
