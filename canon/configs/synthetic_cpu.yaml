# The shipped synthetic-human model's CPU recipe (2 cores): cpu_small's network and step size,
# trained in the canonical frame (facing +z, y up; turned there by canon.training.frame at test time)
# with a +-15 degree jitter, in any units, on samples spread uniformly
# over the surface. Train it on `prepare anny` data (generator v3 poses, --pose-scale 1.0).
name: synthetic_cpu
k: 50
width: 0.5
norm: layer
n_points: 512
normalize: unit      # centroid and RMS radius of a voxel thinning: no units, no density bias
sampling: area       # training points uniform over the surface (anny's hands/face are dense)
rotation: up         # a jitter about the vertical: shapes arrive turned to face +z (canon.training.frame)
rotation_deg: 15.0
up_axis: 1
flip_axis: 0
lam: 1.0             # lambda = gamma = 1: better than the paper's 5 / 5 on FAUST_r val
gam: 1.0
batch_size: 4
lr: 1.0e-3
steps: 20000
seed: 0
log_every: 20
val_every: 250
val_pairs: 20
ckpt_every: 250
