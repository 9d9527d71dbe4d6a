# The Marin et al. 2020 baseline (canon.baselines.marin) at cpu_small's size: 512 points, batch 4, half
# width, Adam 1e-3, no augmentation. Two stages, each a run of its own (docs/training.md):
#   stage 1 (this file):   the basis network, k = 20 (the paper's)
#   stage 2 (--set marin_stage=desc --init STAGE1/best.pt): the descriptor network,
#                          d = 40 (the paper's), on the frozen basis
# Stage 1's val_err is the oracle error (C fitted to the ground truth), stage 2's the
# baseline's own (C from the descriptors).
name: marin_cpu
method: marin
marin_stage: basis
marin_d: 40
k: 20
width: 0.5
norm: layer
n_points: 512
normalize: center
rotation: none       # as cpu_small: benchmark shapes are aligned
up_axis: 1
lam: 0.0             # no symmetry terms in this method
gam: 0.0
batch_size: 4
lr: 1.0e-3
steps: 600
seed: 0
log_every: 10
val_every: 100
val_pairs: 20
ckpt_every: 100
