# Parts of people (plane cuts, geodesic holes, single depth views) matched to whole bodies,
# with the xyz DiffusionNet: faust_r_dn_xyz's network and losses (xyz input at unit RMS
# radius, each shape by its own, y up, facing +z as FAUST_r), fine-tuned from
# `canon/models/faust_r_dn_xyz.pt` (`--init`) on a `prepare parts --split train,val` folder
# (pairing "parts": part -> another whole shape), one pair in five two whole shapes so that
# wholes still match. A short schedule at a lower rate: the network already matches wholes.
name: people_partial_dn
backbone: diffusionnet
dn_width: 128
dn_blocks: 4
dn_inputs: xyz
dn_k_eig: 128
dn_cloud_aug: 0.3     # a training shape is seen through its point cloud's operators with p = 0.3
k: 50
n_points: 2000
normalize: unit
scale_from: self
rotation: up
rotation_deg: 15.0
up_axis: 1
flip_axis: 0
lam: 1.0
gam: 1.0
whole_pairs: 0.2
batch_size: 1
lr: 2.0e-4
lr_warmup_steps: 50
grad_clip: 1.0
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 1500
precision: float32
steps: 1500
seed: 1
log_every: 10
val_every: 250
val_pairs: 20
ckpt_every: 50
