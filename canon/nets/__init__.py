"""The networks: the PointNet of the paper (:mod:`.pointnet`), the DiffusionNet backbone
(:mod:`.diffusionnet`), the canonical-frame network (:mod:`.frame`), the Marin et al. 2020
baseline's two networks (:mod:`.marin`), what a network is fed (:mod:`.inputs`), and the
torch-free forward of the PointNet, the frame network and DiffusionNet (:mod:`.numpy_forward`,
:mod:`.numpy_diffusionnet`). Imports nothing here, so that the NumPy forward loads without
torch."""
