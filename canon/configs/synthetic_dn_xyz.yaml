# DiffusionNet on xyz input in the canonical frame, trained on the synthetic anny humans
# (`prepare anny --remesh-train` data: every training body remeshed on its own): the
# synthetic_dn recipe with coordinates instead of WKS, as faust_r_dn_xyz is faust_r_dn's.
# anny bodies are y up, facing +z; test shapes are brought into that frame by an intrinsic
# 3D frame attached after training (`python -m canon.frame attach`), so training turns are
# a jitter about the up axis, and a share of the training shapes is seen through its point
# cloud's operators. Meant to run in resumable stages on 2 cores.
name: synthetic_dn_xyz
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
lr_decay_steps: 8000
precision: float32
steps: 8000
seed: 0
log_every: 10
val_every: 500
val_pairs: 20
ckpt_every: 50
