# The paper's full-shape setting (SURREAL training, FAUST test): Sharma & Ovsjanikov, Sec. 4.
# L = L_euc + lam * L_lin + gam * L_comm.
name: paper_full
k: 50
width: 1.0
norm: layer         # per-point LayerNorm (see canon/nets/pointnet.py)
n_points: 3000        # random (symmetric-closed) subsample per shape per step
normalize: center
rotation: up          # "random rotations": the paper does not say which; about the up axis
up_axis: 1
flip_axis: 0
lam: 5.0
gam: 5.0
batch_size: 20        # pairs per step
lr: 1.0e-4            # Adam
steps: 100000         # the paper validated the iteration count; best.pt keeps the best
seed: 0
log_every: 50
val_every: 1000
val_pairs: 20
ckpt_every: 1000
