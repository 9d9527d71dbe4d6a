# SHREC'16 partial shapes (cuts and holes -> the null shape of their class) with the xyz
# DiffusionNet, from scratch: faust_r_dn_xyz's network (4 blocks x 128, 128 eigenpairs, xyz
# input at unit RMS radius, each shape by its own) under the paper's partial weights
# (lambda = 1, gamma = 0.1). Train it on `prepare shrec16` data (pairing "target"). The shapes
# are z up, x the left-right axis, and mostly face their null shape's way, hence the
# `partial_cpu` jitter of +-30 degrees about z. The network sees the whole mesh (a partial
# shape of 1400-9000 vertices, a null shape of 10000); the losses use 2000 of its vertices.
# Measured, not shipped (docs/partial.md): val 27.5 / 28.1 / 26.1 at steps 250 / 500 / 750
# while the training loss fell threefold (WKS input: 44.2 / 42.4 / 40.3); the PointNet's
# best is 15.09.
name: shrec16_partial_dn
backbone: diffusionnet
dn_width: 128
dn_blocks: 4
dn_inputs: xyz
dn_k_eig: 128
k: 50
n_points: 2000
normalize: unit
rotation: up
rotation_deg: 30.0
up_axis: 2
flip_axis: 0
lam: 1.0
gam: 0.1
batch_size: 1
lr: 5.0e-4
lr_warmup_steps: 250
grad_clip: 1.0
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 3000
precision: float32
steps: 3000
seed: 0
log_every: 10
val_every: 250
val_pairs: 16
ckpt_every: 50
