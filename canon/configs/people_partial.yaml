# Parts of people (plane cuts, geodesic holes, single depth views) matched to whole bodies,
# on 2 CPU cores: the full-shape `faust_r` model's setting (width 1.0, 2048 points, `unit`
# normalisation, lambda = gamma = 1, +-15 degree turns about y and exp U(+-0.1) scale), fine-
# tuned on a `prepare parts --split train,val` folder (pairing "parts": part -> another
# whole shape), with one pair in five two whole shapes so that wholes still match. Every
# input, part or whole, is centred and scaled by its own RMS radius (`scale_from: self`),
# so part and whole need not share units; y up, facing +z, as FAUST_r.
name: people_partial
k: 50
width: 1.0
norm: layer
n_points: 2048
normalize: unit
scale_from: self
scale_aug: 0.1
rotation: up
rotation_deg: 15.0
up_axis: 1
flip_axis: 0
lam: 1.0
gam: 1.0
whole_pairs: 0.2
batch_size: 4
lr: 2.0e-4
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 4000
steps: 4000
seed: 0
log_every: 20
val_every: 250
val_pairs: 20
ckpt_every: 50
