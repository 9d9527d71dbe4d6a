# A small preset that learns something useful on a laptop CPU in ~5-10 minutes (2 cores):
# the paper's losses and weights on a narrower network, fewer points and pairs per step.
name: cpu_small
k: 50
width: 0.5
norm: layer
n_points: 512
normalize: center
rotation: none       # no augmentation: benchmark shapes are aligned and it learns much faster
up_axis: 1
flip_axis: 0
lam: 5.0
gam: 5.0
batch_size: 4
lr: 1.0e-3
steps: 600           # ~1.3-3 pairs/s on 2 busy cores; FAUST_r val error 19.1 -> 17.3 by step 300
seed: 0
log_every: 10
val_every: 100
val_pairs: 20
ckpt_every: 100
