# DiffusionNet under canon's three losses on FAUST_r (000-071 train, 072-079 val):
# WKS input (intrinsic: any rotation, any units), the paper's 4 blocks x 128 channels,
# 128 eigenpairs; the losses on a 2000-point symmetric-closed subsample of each shape.
name: faust_r_dn
backbone: diffusionnet
dn_width: 128
dn_blocks: 4
dn_inputs: wks
dn_k_eig: 128
k: 50
n_points: 2000
normalize: unit       # the loss coordinates at unit RMS radius (and the xyz input, if chosen)
rotation: so3         # moves only the loss coordinates for intrinsic inputs (no effect);
                      # the augmentation xyz inputs need
flip_axis: 0
lam: 1.0
gam: 1.0
batch_size: 1         # one pair a step (4 shapes at full resolution: X, X_f, Y, Y_f)
lr: 5.0e-4
lr_warmup_steps: 250  # the rate rises linearly over the first 250 steps
grad_clip: 1.0        # global L2 norm of the gradients
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 4000
precision: float32
steps: 4000           # the shipped faust_r_dn: 69 min on 2 AVX2 cores (float32)
seed: 1               # of seeds 0 and 1 at 800 steps, the better on val (3.43 against 12.1)
log_every: 10
val_every: 500
val_pairs: 20
ckpt_every: 50
