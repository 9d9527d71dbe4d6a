# DiffusionNet on xyz input in the canonical frame, FAUST_r (000-071 train, 072-079 val):
# the faust_r_dn recipe with coordinates instead of WKS. Coordinates are the same on a mesh
# and on its point cloud, so only the operators change between them; the shapes are brought
# into the training frame at test time by the intrinsic 3D frame (attached after training,
# `python -m canon.frame attach --intrinsic faust_r_dn`), so training turns are a jitter
# about the up axis, and a share of the training shapes is seen through its point cloud's
# operators.
name: faust_r_dn_xyz
backbone: diffusionnet
dn_width: 128
dn_blocks: 4
dn_inputs: xyz
dn_k_eig: 128
dn_cloud_aug: 0.3     # a training shape is seen through its point cloud's operators with p = 0.3
k: 50
n_points: 2000
normalize: unit       # the xyz input and the loss coordinates at unit RMS radius
rotation: up
rotation_deg: 15.0    # a jitter about y: the intrinsic frame brings test shapes upright
up_axis: 1
flip_axis: 0
lam: 1.0
gam: 1.0
batch_size: 1
lr: 5.0e-4
lr_warmup_steps: 250
grad_clip: 1.0
lr_schedule: cosine
lr_min: 1.0e-5
lr_decay_steps: 4000
precision: float32
steps: 4000
seed: 1
log_every: 10
val_every: 500
val_pairs: 20
ckpt_every: 50
