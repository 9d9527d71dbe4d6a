# The paper's partial-shape setting (SHREC'16 holes / cuts): lambda = 1, gamma = 0.1.
# L = L_euc + lam * L_lin + gam * L_comm.
name: partial
k: 50
width: 1.0
norm: layer         # per-point LayerNorm (see canon/nets/pointnet.py)
n_points: 3000        # random (symmetric-closed) subsample per shape per step
normalize: center
rotation: up          # "random rotations": the paper does not say which; about the up axis
up_axis: 2            # SHREC'16 (and TOSCA) shapes are z up: they stand on z = 0
flip_axis: 0
lam: 1.0
gam: 0.1
batch_size: 20        # pairs per step
lr: 1.0e-4            # Adam
steps: 100000         # the paper validated the iteration count; best.pt keeps the best
seed: 0
log_every: 50
val_every: 1000
val_pairs: 20
ckpt_every: 1000
