# DiffusionNet under canon's three losses on the synthetic anny humans: `prepare anny
# --remesh-train` data (every training body remeshed on its own, so that the network does not
# learn anny's one connectivity; validation on remeshed bodies too). The faust_r_dn network
# (WKS input: any rotation, any units; 4 blocks x 128 channels, 128 eigenpairs) and losses on
# a 2000-vertex subsample of each shape; a long cosine schedule, meant to run in resumable
# stages on 2 cores.
name: synthetic_dn
backbone: diffusionnet
dn_width: 128
dn_blocks: 4
dn_inputs: wks
dn_k_eig: 128
k: 50
n_points: 2000
normalize: unit
rotation: so3         # moves only the loss coordinates for intrinsic inputs (no effect)
flip_axis: 0
lam: 1.0
gam: 1.0
batch_size: 1         # one pair a step (4 shapes at full resolution: X, X_f, Y, Y_f)
lr: 1.0e-3
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 8000
precision: float32
steps: 8000
seed: 0
log_every: 10
val_every: 250
val_pairs: 20
ckpt_every: 50
