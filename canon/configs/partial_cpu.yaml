# SHREC'16 partial shapes (cuts and holes -> the null shape of their class) on 2 CPU cores:
# the `partial` preset's losses (lambda = 1, gamma = 0.1) with cpu_small's network width, 1024
# points and 4 pairs a step (~1.5 s a step at load ~3). Train it on `prepare shrec16` data
# (pairing "target"). The shapes are z-up (TOSCA-like: every shape stands on z = 0, x is the
# left-right axis) and mostly face the null shape's way: the turn about z between a partial
# shape and its ground-truth points is under 10 degrees for half of them, under 25 for 3/4
# (up to ~170 for a few); hence a +-30 degree jitter about z (any turn about z plateaued
# at val 24.6-25.8 over steps 100-300, see docs/partial.md). `unit` normalisation: the units are ~50-190 per shape (with `center` the first
# layer would see inputs of magnitude ~100); the price is that a partial shape is scaled
# by its own visible size (its RMS radius is 0.6-1.0 of the null shape's).
name: partial_cpu
k: 50
width: 0.5
norm: layer
n_points: 1024
normalize: unit
rotation: up
rotation_deg: 30.0
up_axis: 2
flip_axis: 0
lam: 1.0
gam: 0.1
batch_size: 4
lr: 1.0e-3
lr_schedule: cosine  # to lr_min over the budget
lr_min: 1.0e-4
lr_decay_steps: 1300
steps: 1300
seed: 0
log_every: 20
val_every: 100
val_pairs: 16
ckpt_every: 50
