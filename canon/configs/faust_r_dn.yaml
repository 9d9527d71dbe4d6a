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
lr: 1.0e-3
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 2000
precision: float32
steps: 2000
seed: 0
log_every: 10
val_every: 250
val_pairs: 20
ckpt_every: 50
