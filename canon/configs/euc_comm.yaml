# Ablation "Euc. Emb. + comm.": no linear-invariance term (lambda = 0), otherwise paper_full.
# L = L_euc + gam * L_comm.
name: euc_comm
k: 50
width: 1.0
norm: layer         # per-point LayerNorm (see canon/nets/pointnet.py)
n_points: 3000        # random (symmetric-closed) subsample per shape per step
normalize: center
rotation: up          # "random rotations": the paper does not say which; about the up axis
up_axis: 1
flip_axis: 0
lam: 0.0
gam: 5.0
batch_size: 20        # pairs per step
lr: 1.0e-4            # Adam
steps: 100000         # the paper validated the iteration count; best.pt keeps the best
seed: 0
log_every: 50
val_every: 1000
val_pairs: 20
ckpt_every: 1000
