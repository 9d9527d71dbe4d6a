# DiffusionNet under canon's three losses on the synthetic anny humans: `prepare anny
# --remesh-train` data (every training body remeshed on its own, so that the network does not
# learn anny's one connectivity; validation on remeshed bodies too). The faust_r_dn network
# (WKS input: any rotation, any units; 4 blocks x 128 channels, 128 eigenpairs) and losses on
# a 2000-vertex subsample of each shape; a linear warm-up, then a long cosine schedule,
# meant to run in resumable stages on 2 cores.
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
# the rate, on the 20 val pairs: 1e-3 diverged from step ~750 (val 34 -> 42); 5e-4 with the
# warm-up and clipping below: 24.9 / 7.5 / 5.5 / 3.6 at steps 250 / 500 / 750 / 1000
# (2.5e-4: 28.0 / 22.4 at 250 / 500)
lr: 5.0e-4
lr_warmup_steps: 250
grad_clip: 1.0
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
