# The sources of the generated tables: `python -m canon tables` fills every block
# <!-- canon-table: NAME --> ... <!-- /canon-table --> of the files below from the reports'
# summary.json; `--check` fails when a block and its reports disagree (tests/test_tables.py
# runs it on this repository); `--rerun DIR --data ALIAS=DIR ...` re-evaluates the reports
# first. Dataset aliases (prepared folders; see docs/data_preparation.md):
#   faust_r_exact: python -m data_tools.prepare faust_r --root FAUST_r --out DIR --geodesics exact --geodesic-splits test
#   faust_r_heat:  python -m data_tools.prepare faust_r --root FAUST_r --out DIR --given-method sparse --geodesics heat
#   faust_r:       python -m data_tools.prepare faust_r --root FAUST_r --out DIR --geodesics heat
#   shrec16:       python -m data_tools.prepare shrec16 --root SHREC16_partial --out DIR --null-symmetry given
#   faust_r_parts:    python -m data_tools.prepare parts --from FAUST_R --out DIR --kinds cuts --keep 0.6:0.8 --per-shape 1
#   faust_r_parts_hv: python -m data_tools.prepare parts --from FAUST_R --out DIR --kinds holes,view --keep 0.35:0.95 --per-shape 1
#     (FAUST_R: the faust_r folder)
#   anny_parts_val:   python -m data_tools.prepare anny --out A --count 1 --val-count 30 --test-count 0 --seed 7 --geodesics none
#                     python -m data_tools.prepare parts --from A --out DIR --split val --kinds cuts,holes,view --keep 0.35:0.95 --per-shape 1 --geodesics heat
# A report without `args` is not rerun (its maps or checkpoint are not in the tree); the
# reason is printed.

reports:
  faust_r_full:
    path: docs/results/faust_r_all80
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --no-intrinsic-frame
  faust_r_full_zoomout:
    path: docs/results/faust_r_all80_zoomout
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --refine zoomout --no-intrinsic-frame
  faust_r_full_scale:
    path: docs/results/faust_r_all80_scale
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --scale 0.2:5 --no-intrinsic-frame
  faust_r_full_up:
    path: docs/results/faust_r_all80_up
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --rotate up --no-intrinsic-frame
  faust_r_euc:
    path: docs/results/faust_r_euc
    data: faust_r_exact
    args: --checkpoint canon/models/faust_r_euc.pt --no-intrinsic-frame
  faust_r_euc_zoomout:
    path: docs/results/faust_r_euc_zoomout_heat
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r_euc.pt --refine zoomout --no-intrinsic-frame
  synthetic:
    path: docs/results/synthetic_stride_faust
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --no-intrinsic-frame
  synthetic_up:
    path: docs/results/synthetic_stride_faust_up
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --rotate up --no-intrinsic-frame
  synthetic_scale:
    path: docs/results/synthetic_stride_faust_scale
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --scale 0.2:5 --no-intrinsic-frame
  synthetic_so3:
    path: docs/results/synthetic_stride_faust_so3
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --rotate so3 --no-intrinsic-frame
  synthetic_zoomout:
    path: docs/results/synthetic_stride_faust_zoomout
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --refine zoomout --no-intrinsic-frame
  faust_r_full_csls:
    path: docs/results/faust_r_all80_csls
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --search csls --no-intrinsic-frame
  faust_r_full_csls_remesh8k:
    path: docs/results/remesh_faust_r_all80_8k_m_csls
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --remesh 8000 --scale 1.6:1.8 --search csls --no-intrinsic-frame
  faust_r_full_remesh8k:
    path: docs/results/remesh_faust_r_all80_8k_m
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --remesh 8000 --scale 1.6:1.8 --no-intrinsic-frame
  faust_r_full_csls_zoomout:
    path: docs/results/faust_r_all80_csls_zoomout
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r.pt --refine zoomout --search csls --no-intrinsic-frame
  faust_r_euc_heat:
    path: docs/results/faust_r_euc_heat
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r_euc.pt --no-intrinsic-frame
  faust_r_full_so3:
    path: docs/results/faust_r_all80_so3
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --rotate so3 --no-intrinsic-frame
  faust_r_full_cloud:
    path: docs/results/faust_r_all80_cloud
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --points 5000 --no-intrinsic-frame
  faust_r_dn_xyz:
    path: docs/results/faust_r_dn_xyz
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn_xyz.pt
  faust_r_dn_xyz_zoomout:
    path: docs/results/faust_r_dn_xyz_zoomout
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn_xyz.pt --refine zoomout
  faust_r_dn_xyz_so3:
    path: docs/results/faust_r_dn_xyz_so3
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn_xyz.pt --rotate so3
  faust_r_dn_xyz_scale:
    path: docs/results/faust_r_dn_xyz_scale
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn_xyz.pt --scale 0.2:5
  faust_r_dn_xyz_cloud:
    path: docs/results/faust_r_dn_xyz_cloud
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn_xyz.pt --points 5000
  faust_r_dn:
    path: docs/results/faust_r_dn
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt
  faust_r_dn_zoomout:
    path: docs/results/faust_r_dn_zoomout
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt --refine zoomout
  faust_r_dn_so3:
    path: docs/results/faust_r_dn_so3
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt --rotate so3
  faust_r_dn_so3_zoomout:
    path: docs/results/faust_r_dn_so3_zoomout
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt --rotate so3 --refine zoomout
  faust_r_dn_scale:
    path: docs/results/faust_r_dn_scale
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt --scale 0.2:5
  faust_r_dn_cloud:
    path: docs/results/faust_r_dn_cloud
    data: faust_r
    args: --checkpoint canon/models/faust_r_dn.pt --points 5000
  faust_r_dn_s2:
    path: docs/results/faust_r_dn_s2
    data: faust_r
  faust_r_dn_s2_cloud:
    path: docs/results/faust_r_dn_s2_cloud
    data: faust_r
  faust_r_dn_cloudaug:
    path: docs/results/faust_r_dn_cloud3k_mesh
    data: faust_r
  faust_r_dn_cloudaug_cloud:
    path: docs/results/faust_r_dn_cloud3k_cloud
    data: faust_r
  faust_r_parts_cuts:
    path: docs/results/faust_r_parts_cuts
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r.pt
  faust_r_parts_cuts_partial:
    path: docs/results/faust_r_parts_cuts_noframe_partial
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r.pt --no-intrinsic-frame --refine partial --max-pairs 40
  faust_r_parts_hv:
    path: docs/results/faust_r_parts_hv
    data: faust_r_parts_hv
    args: --checkpoint canon/models/faust_r.pt
  faust_r_dn_xyz_parts_cuts:
    path: docs/results/faust_r_dn_xyz_parts_cuts
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_dn_xyz.pt --max-pairs 76
  faust_r_partial_dn_cuts:
    path: docs/results/faust_r_partial_dn_cuts
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_partial_dn.pt
  faust_r_partial_dn_cuts_refine:
    path: docs/results/faust_r_partial_dn_cuts_refine
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_partial_dn.pt --refine partial --max-pairs 40
  faust_r_partial_dn_whole:
    path: docs/results/faust_r_partial_dn_whole
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_partial_dn.pt --split whole
  faust_r_partial_dn_hv:
    path: docs/results/faust_r_partial_dn_hv
    data: faust_r_parts_hv
    args: --checkpoint canon/models/faust_r_partial_dn.pt
  anny_parts_faust_r_partial_dn:
    path: docs/results/anny_parts_faust_r_partial_dn
    data: anny_parts_val
    args: --checkpoint canon/models/faust_r_partial_dn.pt --split val --max-pairs 270
  faust_r_partial_cuts:
    path: docs/results/faust_r_partial_parts_cuts
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_partial.pt
  faust_r_partial_cuts_refine:
    path: docs/results/faust_r_partial_parts_cuts_refine
    data: faust_r_parts
    args: --checkpoint canon/models/faust_r_partial.pt --refine partial --max-pairs 40
  faust_r_partial_hv:
    path: docs/results/faust_r_partial_parts_hv
    data: faust_r_parts_hv
    args: --checkpoint canon/models/faust_r_partial.pt
  faust_r_partial_whole:
    path: docs/results/faust_r_partial_whole
    data: faust_r
    args: --checkpoint canon/models/faust_r_partial.pt
  anny_parts_faust_r:
    path: docs/results/anny_parts_faust_r
    data: anny_parts_val
    args: --checkpoint canon/models/faust_r.pt --split val --max-pairs 270
  anny_whole_faust_r:
    path: docs/results/anny_whole_faust_r
    data: anny_parts_val
    args: --checkpoint canon/models/faust_r.pt --split whole --max-pairs 270
  anny_parts_faust_r_partial:
    path: docs/results/anny_parts_faust_r_partial
    data: anny_parts_val
    args: --checkpoint canon/models/faust_r_partial.pt --split val --max-pairs 270
  faust_r_euc_csls:
    path: docs/results/faust_r_euc_csls
    data: faust_r_heat
    args: --checkpoint canon/models/faust_r_euc.pt --search csls --no-intrinsic-frame
  synthetic_csls:
    path: docs/results/synthetic_stride_faust_csls
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --search csls --no-intrinsic-frame
  synthetic_csls_up:
    path: docs/results/synthetic_stride_faust_csls_up
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --rotate up --search csls --no-intrinsic-frame
  synthetic_csls_zoomout:
    path: docs/results/synthetic_stride_faust_csls_zoomout
    data: faust_r_heat
    args: --checkpoint canon/models/synthetic.pt --refine zoomout --search csls --no-intrinsic-frame
  partial_full:
    path: docs/results/shrec16_partial_long
    data: shrec16
    args: --checkpoint canon/models/shrec16_partial.pt
  partial_refine:
    path: docs/results/shrec16_partial_refine
    data: shrec16
    args: --checkpoint canon/models/shrec16_partial.pt --refine partial
  partial_dn:
    path: docs/results/shrec16_partial_dn
    data: shrec16
    args: --checkpoint canon/models/shrec16_partial_dn.pt
  partial_dn_refine:
    path: docs/results/shrec16_partial_dn_refine
    data: shrec16
    args: --checkpoint canon/models/shrec16_partial_dn.pt --refine partial --zoomout 20:140:5
  partial_full_1000:            # the shipped model's first 1000 steps; not shipped
    path: docs/results/shrec16_partial_full
    data: shrec16
  partial_euc:                  # its checkpoint is not shipped (docs/partial.md retrains it)
    path: docs/results/shrec16_partial_euc
    data: shrec16
  partial_euc_long:             # the shipped model's budget, 1000 + 2500 steps; not shipped
    path: docs/results/shrec16_partial_euc_long
    data: shrec16

  marin_shrec16:                # Marin et al. 2020, 3500 + 3500 steps (docs/results.md); not shipped
    path: docs/results/marin_shrec16
    data: shrec16
  # the paper's curves and the ablation (docs/results.md gives the commands; their
  # checkpoints are not in the tree)
  curves_full_k10_n5000:
    path: docs/results/paper_curves/full_k10_n5000
    data: faust_r_heat
  curves_full_k20_n5000:
    path: docs/results/paper_curves/full_k20_n5000
    data: faust_r_heat
  curves_full_k50_n5000:
    path: docs/results/paper_curves/full_k50_n5000
    data: faust_r_heat
  curves_full_k80_n5000:
    path: docs/results/paper_curves/full_k80_n5000
    data: faust_r_heat
  curves_marin_k10_n5000:
    path: docs/results/paper_curves/marin_k10_n5000
    data: faust_r_heat
  curves_marin_k20_n5000:
    path: docs/results/paper_curves/marin_k20_n5000
    data: faust_r_heat
  curves_full_k50_n1000:
    path: docs/results/paper_curves/full_k50_n1000
    data: faust_r_heat
  curves_full_k50_n3000:
    path: docs/results/paper_curves/full_k50_n3000
    data: faust_r_heat
  curves_marin_k20_n1000:
    path: docs/results/paper_curves/marin_k20_n1000
    data: faust_r_heat
  curves_marin_k20_n3000:
    path: docs/results/paper_curves/marin_k20_n3000
    data: faust_r_heat
  curves_euc_n5000:
    path: docs/results/paper_curves/euc_n5000
    data: faust_r_heat
  curves_euccomm_n5000:
    path: docs/results/paper_curves/euccomm_n5000
    data: faust_r_heat
  curves_full_k50_n5000_p500:
    path: docs/results/paper_curves/full_k50_n5000_p500
    data: faust_r_heat
  curves_full_k50_n5000_p1000:
    path: docs/results/paper_curves/full_k50_n5000_p1000
    data: faust_r_heat
  curves_full_k50_n5000_p2000:
    path: docs/results/paper_curves/full_k50_n5000_p2000
    data: faust_r_heat
  curves_full_k50_n5000_p3000:
    path: docs/results/paper_curves/full_k50_n5000_p3000
    data: faust_r_heat
  curves_full_k50_n5000_pall:
    path: docs/results/paper_curves/full_k50_n5000_pall
    data: faust_r_heat
  curves_marin_k20_n5000_p500:
    path: docs/results/paper_curves/marin_k20_n5000_p500
    data: faust_r_heat
  curves_marin_k20_n5000_p1000:
    path: docs/results/paper_curves/marin_k20_n5000_p1000
    data: faust_r_heat
  curves_marin_k20_n5000_p2000:
    path: docs/results/paper_curves/marin_k20_n5000_p2000
    data: faust_r_heat
  curves_marin_k20_n5000_p3000:
    path: docs/results/paper_curves/marin_k20_n5000_p3000
    data: faust_r_heat
  curves_marin_k20_n5000_pall:
    path: docs/results/paper_curves/marin_k20_n5000_pall
    data: faust_r_heat
  curves_full_k50_n5000_s1:
    path: docs/results/paper_curves/full_k50_n5000_s1
    data: faust_r_heat
  curves_euc_n5000_s1:
    path: docs/results/paper_curves/euc_n5000_s1
    data: faust_r_heat
  curves_euccomm_n5000_s1:
    path: docs/results/paper_curves/euccomm_n5000_s1
    data: faust_r_heat
  faust_r_frame:
    path: docs/results/faust_r_frame
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt
  faust_r_frame_so3:
    path: docs/results/faust_r_frame_so3
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --rotate so3
  faust_r_frame_up:
    path: docs/results/faust_r_frame_up
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --rotate up
  faust_r_frame_zoomout:
    path: docs/results/faust_r_frame_zoomout
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --refine zoomout
  faust_r_frame_cloud:
    path: docs/results/faust_r_frame_cloud
    data: faust_r
    args: --checkpoint canon/models/faust_r.pt --points 5000
  faust_r_euc_frame:
    path: docs/results/faust_r_euc_frame
    data: faust_r
    args: --checkpoint canon/models/faust_r_euc.pt
  faust_r_euc_frame_so3:
    path: docs/results/faust_r_euc_frame_so3
    data: faust_r
    args: --checkpoint canon/models/faust_r_euc.pt --rotate so3
  synthetic_frame:
    path: docs/results/synthetic_frame
    data: faust_r
    args: --checkpoint canon/models/synthetic.pt
  synthetic_frame_so3:
    path: docs/results/synthetic_frame_so3
    data: faust_r
    args: --checkpoint canon/models/synthetic.pt --rotate so3
  faust_r_euc_frame_zoomout:
    path: docs/results/faust_r_euc_frame_zoomout
    data: faust_r
    args: --checkpoint canon/models/faust_r_euc.pt --refine zoomout
  synthetic_frame_zoomout:
    path: docs/results/synthetic_frame_zoomout
    data: faust_r
    args: --checkpoint canon/models/synthetic.pt --refine zoomout

  synthetic_dn:
    path: docs/results/synthetic_dn
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt
  synthetic_dn_zoomout:
    path: docs/results/synthetic_dn_zoomout
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --refine zoomout
  synthetic_dn_adapt:
    path: docs/results/synthetic_dn_adapt
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --adapt 60
  synthetic_dn_adapt_zoomout:   # the maps of synthetic_dn_adapt (--save-maps), re-scored with ZoomOut
    path: docs/results/synthetic_dn_adapt_zoomout
    data: faust_r
  synthetic_dn_so3:
    path: docs/results/synthetic_dn_so3
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --rotate so3
  synthetic_dn_so3_zoomout:
    path: docs/results/synthetic_dn_so3_zoomout
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --rotate so3 --refine zoomout
  synthetic_dn_scale:
    path: docs/results/synthetic_dn_scale
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --scale 0.2:5
  synthetic_dn_cloud:
    path: docs/results/synthetic_dn_cloud
    data: faust_r
    args: --checkpoint canon/models/synthetic_dn.pt --points 5000
  synthetic_frame_cloud:
    path: docs/results/synthetic_frame_cloud
    data: faust_r
    args: --checkpoint canon/models/synthetic.pt --points 5000
  dn_abl_euc_s0:
    path: docs/results/dn_abl_euc_s0
    data: faust_r
  dn_abl_euc_s1:
    path: docs/results/dn_abl_euc_s1
    data: faust_r
  dn_abl_comm_s0:
    path: docs/results/dn_abl_comm_s0
    data: faust_r
  dn_abl_comm_s1:
    path: docs/results/dn_abl_comm_s1
    data: faust_r
  dn_abl_full_s0:
    path: docs/results/dn_abl_full_s0
    data: faust_r
  dn_abl_full_s1:
    path: docs/results/dn_abl_full_s1
    data: faust_r
  dn_xyz_s0:
    path: docs/results/dn_xyz_s0
    data: faust_r
  dn_xyz_s0_so3:
    path: docs/results/dn_xyz_s0_so3
    data: faust_r
  dn_xyz_s0_cloud:
    path: docs/results/dn_xyz_s0_cloud
    data: faust_r
tables:
  shipped_models:
    file: README.md
    header: [model, for, FAUST_r test, + ZoomOut, flip rate]
    rows:
      - ["[`faust_r`](canon/models/faust_r.md)", "human meshes or point clouds, any rotation, any units", "{faust_r_frame:mean}", "{faust_r_frame_zoomout:mean}", "{faust_r_frame:flip_rate}"]
      - ["[`faust_r_euc`](canon/models/faust_r_euc.md)", "the Euclidean-loss baseline; FAUST_r's units", "{faust_r_euc_frame:mean}", "{faust_r_euc_frame_zoomout:mean}", "{faust_r_euc_frame:flip_rate}"]
      - ["[`synthetic`](canon/models/synthetic.md)", "humans, any rotation, any units; never saw FAUST_r", "{synthetic_frame:mean}", "{synthetic_frame_zoomout:mean}", "{synthetic_frame:flip_rate}"]
      - ["[`faust_r_dn`](canon/models/faust_r_dn.md)", "meshes, any rotation, any units (DiffusionNet; most accurate)", "**{faust_r_dn:mean}**", "**{faust_r_dn_zoomout:mean}**", "{faust_r_dn:flip_rate}"]
      - ["[`faust_r_dn_xyz`](canon/models/faust_r_dn_xyz.md)", "as `faust_r`; DiffusionNet, best on clouds", "{faust_r_dn_xyz:mean}", "{faust_r_dn_xyz_zoomout:mean}", "{faust_r_dn_xyz:flip_rate}"]
      - ["[`synthetic_dn`](canon/models/synthetic_dn.md)", "as `faust_r_dn`; never saw FAUST_r", "{synthetic_dn:mean}; `--adapt 60`: **{synthetic_dn_adapt:mean}**", "{synthetic_dn_zoomout:mean}; adapted: **{synthetic_dn_adapt_zoomout:mean}**", "{synthetic_dn:flip_rate}"]
  frame_rotation:
    file: docs/matching.md
    header: [model, "upright, no 3D frame", upright, "turned about y (`--rotate up`)", "rotated on SO(3) (`--rotate so3`)", "flip rate, SO(3)", "SO(3), no 3D frame"]
    rows:
      - ["`faust_r`", "{faust_r_full:mean}", "**{faust_r_frame:mean}**", "{faust_r_frame_up:mean}", "**{faust_r_frame_so3:mean}**", "{faust_r_frame_so3:flip_rate}", "{faust_r_full_so3:mean}"]
      - ["`faust_r_euc`", "{faust_r_euc_heat:mean}", "**{faust_r_euc_frame:mean}**", "", "**{faust_r_euc_frame_so3:mean}**", "{faust_r_euc_frame_so3:flip_rate}", ""]
      - ["`synthetic`", "{synthetic:mean}", "**{synthetic_frame:mean}**", "", "**{synthetic_frame_so3:mean}**", "{synthetic_frame_so3:flip_rate}", "{synthetic_so3:mean}"]
  dn_vs_pointnet:
    file: docs/diffusionnet.md
    header: ["FAUST_r test", "`faust_r` (PointNet, with its 3D frame)", "`faust_r_dn` (DiffusionNet)", "`faust_r_dn_xyz` (DiffusionNet, xyz)", "`synthetic` (PointNet, with its 3D frame)", "`synthetic_dn` (DiffusionNet)", "reports"]
    rows:
      - ["nearest neighbour", "{faust_r_frame:mean}", "**{faust_r_dn:mean}**", "{faust_r_dn_xyz:mean}", "{synthetic_frame:mean}", "**{synthetic_dn:mean}**", "`faust_r_frame/`, `faust_r_dn/`, `synthetic_frame/`, `synthetic_dn/`, `faust_r_dn_xyz/`"]
      - ["+ ZoomOut (`--refine zoomout`; the DiffusionNet models' own sizes)", "{faust_r_frame_zoomout:mean}", "**{faust_r_dn_zoomout:mean}**", "{faust_r_dn_xyz_zoomout:mean}", "{synthetic_frame_zoomout:mean}", "**{synthetic_dn_zoomout:mean}**", "`faust_r_frame_zoomout/`, `faust_r_dn_zoomout/`, `synthetic_frame_zoomout/`, `synthetic_dn_zoomout/`, `faust_r_dn_xyz_zoomout/`"]
      - ["flip rate (nearest neighbour)", "{faust_r_frame:flip_rate}", "{faust_r_dn:flip_rate}", "{faust_r_dn_xyz:flip_rate}", "{synthetic_frame:flip_rate}", "{synthetic_dn:flip_rate}", ""]
      - ["each shape rotated on SO(3) (`--rotate so3`)", "{faust_r_frame_so3:mean}", "**{faust_r_dn_so3:mean}**", "{faust_r_dn_xyz_so3:mean}", "{synthetic_frame_so3:mean}", "**{synthetic_dn_so3:mean}**", "`faust_r_frame_so3/`, `faust_r_dn_so3/`, `synthetic_frame_so3/`, `synthetic_dn_so3/`, `faust_r_dn_xyz_so3/`"]
      - ["the same, flip rate", "{faust_r_frame_so3:flip_rate}", "{faust_r_dn_so3:flip_rate}", "{faust_r_dn_xyz_so3:flip_rate}", "{synthetic_frame_so3:flip_rate}", "{synthetic_dn_so3:flip_rate}", ""]
      - ["the same, no 3D frame (`--no-intrinsic-frame`)", "{faust_r_full_so3:mean}", "", "", "{synthetic_so3:mean}", "", "`faust_r_all80_so3/`, `synthetic_stride_faust_so3/`"]
      - ["rotated on SO(3), + ZoomOut", "", "**{faust_r_dn_so3_zoomout:mean}**", "", "", "**{synthetic_dn_so3_zoomout:mean}**", "`faust_r_dn_so3_zoomout/`, `synthetic_dn_so3_zoomout/`"]
      - ["each shape scaled by 0.2–5 (`--scale 0.2:5`; PointNet without its 3D frame)", "{faust_r_full_scale:mean}", "{faust_r_dn_scale:mean}", "{faust_r_dn_xyz_scale:mean}", "{synthetic_scale:mean}", "{synthetic_dn_scale:mean}", "`faust_r_all80_scale/`, `faust_r_dn_scale/`, `synthetic_stride_faust_scale/`, `synthetic_dn_scale/`, `faust_r_dn_xyz_scale/`"]
      - ["point clouds: the vertices without faces (`--points 5000`)", "{faust_r_frame_cloud:mean}", "{faust_r_dn_cloud:mean}", "**{faust_r_dn_xyz_cloud:mean}**", "**{synthetic_frame_cloud:mean}**", "{synthetic_dn_cloud:mean}", "`faust_r_frame_cloud/`, `faust_r_dn_cloud/`, `synthetic_frame_cloud/`, `synthetic_dn_cloud/`, `faust_r_dn_xyz_cloud/`"]
      - ["point clouds, flip rate", "{faust_r_frame_cloud:flip_rate}", "{faust_r_dn_cloud:flip_rate}", "{faust_r_dn_xyz_cloud:flip_rate}", "{synthetic_frame_cloud:flip_rate}", "{synthetic_dn_cloud:flip_rate}", ""]
      - ["training on 2 cores (AVX2, float32)", "not logged in one place (about 14,500 steps from `synthetic`; its card)", "69 min (4000 steps)", "76 min (4000 steps)", "not logged in one place (seven stages; its card)", "about 190 min (8000 steps) + 45 min of data", "the cards, `faust_r_dn_train/`, `synthetic_dn_train/`, `faust_r_dn_xyz_train/`"]
  dn_ablation:
    file: docs/diffusionnet.md
    header: ["losses (DiffusionNet, WKS, 800 steps from scratch)", seed 0, seed 1, "flip rate (seed 0 / 1)", "median (seed 0 / 1)", the paper (PointNet)]
    rows:
      - ["Euc. Emb.: L_euc only (`--set lam=0 --set gam=0`)", "**{dn_abl_euc_s0:mean}**", "{dn_abl_euc_s1:mean}", "{dn_abl_euc_s0:flip_rate} / {dn_abl_euc_s1:flip_rate}", "{dn_abl_euc_s0:median} / {dn_abl_euc_s1:median}", "12"]
      - ["+ comm.: L_euc + L_comm (`--set lam=0`)", "{dn_abl_comm_s0:mean}", "{dn_abl_comm_s1:mean}", "{dn_abl_comm_s0:flip_rate} / {dn_abl_comm_s1:flip_rate}", "{dn_abl_comm_s0:median} / {dn_abl_comm_s1:median}", "10"]
      - ["+ comm. + lin. inv.: the full loss (λ = γ = 1)", "{dn_abl_full_s0:mean}", "**{dn_abl_full_s1:mean}**", "{dn_abl_full_s0:flip_rate} / {dn_abl_full_s1:flip_rate}", "{dn_abl_full_s0:median} / {dn_abl_full_s1:median}", "**5**"]
  dn_inputs:
    file: docs/diffusionnet.md
    header: ["input (full loss, 800 steps, seed 0)", upright, "each shape rotated on SO(3) (`--rotate so3`)", "point clouds (`--points 5000`)", "flip rate (upright / SO(3) / clouds)", reports]
    rows:
      - ["WKS (`dn_inputs: wks`, the default)", "**{dn_abl_full_s0:mean}**", "as upright: the input is intrinsic (the shipped WKS models score the same both ways)", "not measured (the shipped WKS models: 5 to 10 times their meshes' error)", "{dn_abl_full_s0:flip_rate}", "`dn_abl_full_s0/`"]
      - ["xyz with random SO(3) training turns (`--set dn_inputs=xyz`)", "{dn_xyz_s0:mean}", "{dn_xyz_s0_so3:mean}", "{dn_xyz_s0_cloud:mean}", "{dn_xyz_s0:flip_rate} / {dn_xyz_s0_so3:flip_rate} / {dn_xyz_s0_cloud:flip_rate}", "`dn_xyz_s0/`, `dn_xyz_s0_so3/`, `dn_xyz_s0_cloud/`"]
  adapt:
    file: docs/matching.md
    header: ["`synthetic_dn`, FAUST_r test (380 pairs)", mean, median, flip rate, report]
    rows:
      - ["nearest neighbour", "{synthetic_dn:mean}", "{synthetic_dn:median}", "{synthetic_dn:flip_rate}", "`synthetic_dn/`"]
      - ["+ ZoomOut (its own 100:150:10)", "{synthetic_dn_zoomout:mean}", "{synthetic_dn_zoomout:median}", "{synthetic_dn_zoomout:flip_rate}", "`synthetic_dn_zoomout/`"]
      - ["`--adapt 60`, then nearest neighbour", "**{synthetic_dn_adapt:mean}**", "{synthetic_dn_adapt:median}", "{synthetic_dn_adapt:flip_rate}", "`synthetic_dn_adapt/`"]
      - ["`--adapt 60`, + ZoomOut (100:150:10)", "**{synthetic_dn_adapt_zoomout:mean}**", "{synthetic_dn_adapt_zoomout:median}", "{synthetic_dn_adapt_zoomout:flip_rate}", "`synthetic_dn_adapt_zoomout/`"]
  dn_cloud_aug:
    file: docs/diffusionnet.md
    header: [FAUST_r test, meshes, "point clouds (`--points 5000`)", "clouds: flip rate", reports]
    rows:
      - ["the starting model (the frame network after its second stage; meshes only)", "**{faust_r_dn_s2:mean}**", "{faust_r_dn_s2_cloud:mean}", "{faust_r_dn_s2_cloud:flip_rate}", "`faust_r_dn_s2/`, `faust_r_dn_s2_cloud/`"]
      - ["+ 3600 steps with `dn_cloud_aug: 0.5` (best on val, step 3000)", "{faust_r_dn_cloudaug:mean}", "**{faust_r_dn_cloudaug_cloud:mean}**", "{faust_r_dn_cloudaug_cloud:flip_rate}", "`faust_r_dn_cloud3k_mesh/`, `faust_r_dn_cloud3k_cloud/`"]
  faust_r_partial_card:
    file: canon/models/faust_r_partial.md
    header: [parts of FAUST_r test bodies, pairs, this model, "`faust_r`", flip rate (this model), reports]
    rows:
      - ["one plane cut keeping 60–80%, nearest neighbour", "{faust_r_partial_cuts:n_pairs}", "**{faust_r_partial_cuts:mean}**", "{faust_r_parts_cuts:mean}", "{faust_r_partial_cuts:flip_rate}", "`faust_r_partial_parts_cuts/`, `faust_r_parts_cuts/`"]
      - ["the same, + partial ZoomOut (`--refine partial`, 15:100:5)", "{faust_r_partial_cuts_refine:n_pairs}", "**{faust_r_partial_cuts_refine:mean}**", "{faust_r_parts_cuts_partial:mean}", "{faust_r_partial_cuts_refine:flip_rate}", "`faust_r_partial_parts_cuts_refine/`, `faust_r_parts_cuts_noframe_partial/`"]
      - ["geodesic holes keeping 35–95%", "{faust_r_partial_hv:breakdown.kind.holes.n_pairs}", "**{faust_r_partial_hv:breakdown.kind.holes.mean}**", "{faust_r_parts_hv:breakdown.kind.holes.mean}", "{faust_r_partial_hv:breakdown.kind.holes.flip_rate}", "`faust_r_partial_parts_hv/`, `faust_r_parts_hv/`"]
      - ["one depth view (35–50% kept)", "{faust_r_partial_hv:breakdown.kind.view.n_pairs}", "**{faust_r_partial_hv:breakdown.kind.view.mean}**", "{faust_r_parts_hv:breakdown.kind.view.mean}", "{faust_r_partial_hv:breakdown.kind.view.flip_rate}", ""]
      - ["whole bodies (the 380 test pairs)", "{faust_r_partial_whole:n_pairs}", "{faust_r_partial_whole:mean}", "**{faust_r_frame:mean}**", "{faust_r_partial_whole:flip_rate}", "`faust_r_partial_whole/`, `faust_r_frame/`"]
      - ["30 generated humans (other bodies, metres, remeshed): cuts, holes, views", "{anny_parts_faust_r_partial:n_pairs}", "{anny_parts_faust_r_partial:mean}", "**{anny_parts_faust_r:mean}**", "{anny_parts_faust_r_partial:flip_rate}", "`anny_parts_faust_r_partial/`, `anny_parts_faust_r/`"]
  faust_r_dn_xyz_card:
    file: canon/models/faust_r_dn_xyz.md
    header: [map, mean, median, flip rate, geodesics, report]
    rows:
      - [nearest neighbour, "**{faust_r_dn_xyz:mean}**", "{faust_r_dn_xyz:median}", "{faust_r_dn_xyz:flip_rate}", "{faust_r_dn_xyz:geodesics_method}", "`docs/results/faust_r_dn_xyz/`"]
      - ["+ ZoomOut (`--refine zoomout`: its own 60:150:10)", "**{faust_r_dn_xyz_zoomout:mean}**", "{faust_r_dn_xyz_zoomout:median}", "{faust_r_dn_xyz_zoomout:flip_rate}", "{faust_r_dn_xyz_zoomout:geodesics_method}", "`docs/results/faust_r_dn_xyz_zoomout/`"]
      - ["nearest neighbour, each mesh rotated on SO(3) (`--rotate so3`)", "{faust_r_dn_xyz_so3:mean}", "{faust_r_dn_xyz_so3:median}", "{faust_r_dn_xyz_so3:flip_rate}", "{faust_r_dn_xyz_so3:geodesics_method}", "`docs/results/faust_r_dn_xyz_so3/`"]
      - ["nearest neighbour, each shape scaled by 0.2–5 (`--scale 0.2:5`)", "{faust_r_dn_xyz_scale:mean}", "{faust_r_dn_xyz_scale:median}", "{faust_r_dn_xyz_scale:flip_rate}", "{faust_r_dn_xyz_scale:geodesics_method}", "`docs/results/faust_r_dn_xyz_scale/`"]
      - ["nearest neighbour, point clouds (`--points 5000`, upright)", "**{faust_r_dn_xyz_cloud:mean}**", "{faust_r_dn_xyz_cloud:median}", "{faust_r_dn_xyz_cloud:flip_rate}", "{faust_r_dn_xyz_cloud:geodesics_method}", "`docs/results/faust_r_dn_xyz_cloud/`"]
  faust_r_dn_card:
    file: canon/models/faust_r_dn.md
    header: [map, mean, median, flip rate, geodesics, report]
    rows:
      - [nearest neighbour, "**{faust_r_dn:mean}**", "{faust_r_dn:median}", "{faust_r_dn:flip_rate}", "{faust_r_dn:geodesics_method}", "`docs/results/faust_r_dn/`"]
      - ["+ ZoomOut (`--refine zoomout`: its own 100:150:10)", "**{faust_r_dn_zoomout:mean}**", "{faust_r_dn_zoomout:median}", "{faust_r_dn_zoomout:flip_rate}", "{faust_r_dn_zoomout:geodesics_method}", "`docs/results/faust_r_dn_zoomout/`"]
      - ["nearest neighbour, each shape rotated on SO(3) (`--rotate so3`)", "{faust_r_dn_so3:mean}", "{faust_r_dn_so3:median}", "{faust_r_dn_so3:flip_rate}", "{faust_r_dn_so3:geodesics_method}", "`docs/results/faust_r_dn_so3/`"]
      - ["+ ZoomOut, rotated on SO(3)", "{faust_r_dn_so3_zoomout:mean}", "{faust_r_dn_so3_zoomout:median}", "{faust_r_dn_so3_zoomout:flip_rate}", "{faust_r_dn_so3_zoomout:geodesics_method}", "`docs/results/faust_r_dn_so3_zoomout/`"]
      - ["nearest neighbour, each shape scaled by 0.2–5 (`--scale 0.2:5`)", "{faust_r_dn_scale:mean}", "{faust_r_dn_scale:median}", "{faust_r_dn_scale:flip_rate}", "{faust_r_dn_scale:geodesics_method}", "`docs/results/faust_r_dn_scale/`"]
      - ["nearest neighbour, point clouds (`--points 5000`)", "{faust_r_dn_cloud:mean}", "{faust_r_dn_cloud:median}", "{faust_r_dn_cloud:flip_rate}", "{faust_r_dn_cloud:geodesics_method}", "`docs/results/faust_r_dn_cloud/`"]
  synthetic_dn_card:
    file: canon/models/synthetic_dn.md
    header: [map, mean, median, flip rate, geodesics, report]
    rows:
      - [nearest neighbour, "**{synthetic_dn:mean}**", "{synthetic_dn:median}", "{synthetic_dn:flip_rate}", "{synthetic_dn:geodesics_method}", "`docs/results/synthetic_dn/`"]
      - ["+ ZoomOut (`--refine zoomout`: its own 100:150:10)", "**{synthetic_dn_zoomout:mean}**", "{synthetic_dn_zoomout:median}", "{synthetic_dn_zoomout:flip_rate}", "{synthetic_dn_zoomout:geodesics_method}", "`docs/results/synthetic_dn_zoomout/`"]
      - ["test-time adaptation (`--adapt 60`), nearest neighbour", "**{synthetic_dn_adapt:mean}**", "{synthetic_dn_adapt:median}", "{synthetic_dn_adapt:flip_rate}", "{synthetic_dn_adapt:geodesics_method}", "`docs/results/synthetic_dn_adapt/`"]
      - ["`--adapt 60` + ZoomOut (100:150:10)", "**{synthetic_dn_adapt_zoomout:mean}**", "{synthetic_dn_adapt_zoomout:median}", "{synthetic_dn_adapt_zoomout:flip_rate}", "{synthetic_dn_adapt_zoomout:geodesics_method}", "`docs/results/synthetic_dn_adapt_zoomout/`"]
      - ["nearest neighbour, each shape rotated on SO(3) (`--rotate so3`)", "{synthetic_dn_so3:mean}", "{synthetic_dn_so3:median}", "{synthetic_dn_so3:flip_rate}", "{synthetic_dn_so3:geodesics_method}", "`docs/results/synthetic_dn_so3/`"]
      - ["+ ZoomOut, rotated on SO(3)", "{synthetic_dn_so3_zoomout:mean}", "{synthetic_dn_so3_zoomout:median}", "{synthetic_dn_so3_zoomout:flip_rate}", "{synthetic_dn_so3_zoomout:geodesics_method}", "`docs/results/synthetic_dn_so3_zoomout/`"]
      - ["nearest neighbour, each shape scaled by 0.2–5 (`--scale 0.2:5`)", "{synthetic_dn_scale:mean}", "{synthetic_dn_scale:median}", "{synthetic_dn_scale:flip_rate}", "{synthetic_dn_scale:geodesics_method}", "`docs/results/synthetic_dn_scale/`"]
      - ["nearest neighbour, point clouds (`--points 5000`)", "{synthetic_dn_cloud:mean}", "{synthetic_dn_cloud:median}", "{synthetic_dn_cloud:flip_rate}", "{synthetic_dn_cloud:geodesics_method}", "`docs/results/synthetic_dn_cloud/`"]
  partial_shipped:
    file: README.md
    header: [model, for, parts, nearest neighbour, "+ `--refine partial`", flip rate]
    rows:
      - ["[`shrec16_partial_dn`](canon/models/shrec16_partial_dn.md)", "animals, people; z up", "SHREC'16 cuts / holes", "**{partial_dn:by_kind.cuts.mean}** / **{partial_dn:by_kind.holes.mean}**", "**{partial_dn_refine:by_kind.cuts.mean}** / **{partial_dn_refine:by_kind.holes.mean}** (20:140:5)", "{partial_dn:all.flip_rate}"]
      - ["[`faust_r_partial_dn`](canon/models/faust_r_partial_dn.md)", "people; y up", "FAUST_r cut by a plane", "**{faust_r_partial_dn_cuts:mean}**", "**{faust_r_partial_dn_cuts_refine:mean}** (40 pairs)", "{faust_r_partial_dn_cuts:flip_rate}"]
  people_partial_dn:
    file: docs/partial.md
    header: &people_partial_dn_header [FAUST_r test bodies, pairs, "`faust_r_partial` (PointNet)", "`faust_r_partial_dn` (DiffusionNet)", "flip rate (`faust_r_partial_dn`)", reports]
    rows: &people_partial_dn_rows
      - ["one plane cut keeping 60–80%, nearest neighbour", "{faust_r_partial_dn_cuts:n_pairs}", "{faust_r_partial_cuts:mean}", "**{faust_r_partial_dn_cuts:mean}**", "{faust_r_partial_dn_cuts:flip_rate}", "`faust_r_partial_parts_cuts/`, `faust_r_partial_dn_cuts/`"]
      - ["the same, + partial ZoomOut (`--refine partial --max-pairs 40`)", "{faust_r_partial_dn_cuts_refine:n_pairs}", "{faust_r_partial_cuts_refine:mean}", "**{faust_r_partial_dn_cuts_refine:mean}**", "{faust_r_partial_dn_cuts_refine:flip_rate}", "`faust_r_partial_parts_cuts_refine/`, `faust_r_partial_dn_cuts_refine/`"]
      - ["geodesic holes keeping 35–95%", "{faust_r_partial_dn_hv:breakdown.kind.holes.n_pairs}", "{faust_r_partial_hv:breakdown.kind.holes.mean}", "**{faust_r_partial_dn_hv:breakdown.kind.holes.mean}**", "{faust_r_partial_dn_hv:breakdown.kind.holes.flip_rate}", "`faust_r_partial_parts_hv/`, `faust_r_partial_dn_hv/`"]
      - ["one depth view (35–50% kept)", "{faust_r_partial_dn_hv:breakdown.kind.view.n_pairs}", "**{faust_r_partial_hv:breakdown.kind.view.mean}**", "{faust_r_partial_dn_hv:breakdown.kind.view.mean}", "{faust_r_partial_dn_hv:breakdown.kind.view.flip_rate}", ""]
      - ["whole bodies (`--split whole`)", "{faust_r_partial_dn_whole:n_pairs}", "{faust_r_partial_whole:mean}", "**{faust_r_partial_dn_whole:mean}**", "{faust_r_partial_dn_whole:flip_rate}", "`faust_r_partial_whole/`, `faust_r_partial_dn_whole/`"]
      - ["30 generated humans (other bodies, metres, remeshed): cuts, holes, views", "{anny_parts_faust_r_partial_dn:n_pairs}", "{anny_parts_faust_r_partial:mean}", "**{anny_parts_faust_r_partial_dn:mean}**", "{anny_parts_faust_r_partial_dn:flip_rate}", "`anny_parts_faust_r_partial/`, `anny_parts_faust_r_partial_dn/`"]
  faust_r_partial_dn_card:
    file: canon/models/faust_r_partial_dn.md
    header: *people_partial_dn_header
    rows: *people_partial_dn_rows
  csls_test:
    file: docs/results.md
    header: [model, test set, nearest neighbour, CSLS (k = 30), "+ ZoomOut: from NN / from CSLS", reports]
    rows:
      - ["`faust_r`", FAUST_r test, "{faust_r_full:mean}", "**{faust_r_full_csls:mean}**", "{faust_r_full_zoomout:mean} / {faust_r_full_csls_zoomout:mean}", "`faust_r_all80{,_csls,_zoomout,_csls_zoomout}/`"]
      - ["`faust_r`", "8k vertices, metres (`--remesh 8000 --scale 1.6:1.8`)", "{faust_r_full_remesh8k:mean}", "**{faust_r_full_csls_remesh8k:mean}**", "", "`remesh_faust_r_all80_8k_m{,_csls}/`"]
      - ["`faust_r_euc`", FAUST_r test, "{faust_r_euc_heat:mean}", "**{faust_r_euc_csls:mean}**", "", "`faust_r_euc_heat/`, `faust_r_euc_csls/`"]
      - ["`synthetic`", FAUST_r test, "{synthetic:mean}", "**{synthetic_csls:mean}**", "{synthetic_zoomout:mean} / {synthetic_csls_zoomout:mean}", "`synthetic_stride_faust{,_csls,_zoomout,_csls_zoomout}/`"]
      - ["`synthetic`", "each shape turned about y (`--rotate up`)", "{synthetic_up:mean}", "**{synthetic_csls_up:mean}**", "", "`synthetic_stride_faust{_up,_csls_up}/`"]
  partial_models:
    file: docs/results.md
    header: [model, cuts, holes, flip rate, how]
    rows:
      - ["`shrec16_partial_dn` (DiffusionNet, xyz; + 176 TOSCA_r parts; 2500 steps)", "**{partial_dn:by_kind.cuts.mean}**", "**{partial_dn:by_kind.holes.mean}**", "{partial_dn:all.flip_rate}", "its card's commands"]
      - ["`shrec16_partial` (full loss, λ = 1, γ = 0.1; 1000 + 2250 steps)", "{partial_full:by_kind.cuts.mean}", "{partial_full:by_kind.holes.mean}", "{partial_full:all.flip_rate}", "its card's commands"]
      - ["the same, its first 1000 steps", "{partial_full_1000:by_kind.cuts.mean}", "{partial_full_1000:by_kind.holes.mean}", "{partial_full_1000:all.flip_rate}", "`python -m canon.train --config partial_cpu --data DIR --out RUN --steps 1000`"]
      - ["Euclidean embedding (λ = γ = 0), 1000 + 2500 steps (the shipped model's budget)", "{partial_euc_long:by_kind.cuts.mean}", "{partial_euc_long:by_kind.holes.mean}", "{partial_euc_long:all.flip_rate}", "the card's two commands with `--set lam=0 --set gam=0`"]
      - ["Euclidean embedding (λ = γ = 0), 1000 steps", "{partial_euc:by_kind.cuts.mean}", "{partial_euc:by_kind.holes.mean}", "{partial_euc:all.flip_rate}", "the same with `--set lam=0 --set gam=0 --steps 1000`"]
      - ["Marin et al. 2020 (k = 20, d = 40; 3500 + 3500 steps, the partial model's input handling)", "{marin_shrec16:by_kind.cuts.mean}", "{marin_shrec16:by_kind.holes.mean}", "{marin_shrec16:all.flip_rate}", "below"]
      - ["the paper: full / Euclidean embedding / Marin et al. 2020", 13 / 20 / 15, 10 / 18 / 12, "", ""]
  synthetic_card:
    file: canon/models/synthetic.md
    header: [test set, map, mean, median, flip rate, report]
    rows:
      - ["FAUST_r test", "nearest neighbour", "**{synthetic_frame:mean}**", "{synthetic_frame:median}", "{synthetic_frame:flip_rate}", "`docs/results/synthetic_frame/`"]
      - ["FAUST_r test", "+ ZoomOut (`--refine zoomout`)", "**{synthetic_frame_zoomout:mean}**", "{synthetic_frame_zoomout:median}", "{synthetic_frame_zoomout:flip_rate}", "`docs/results/synthetic_frame_zoomout/`"]
      - ["FAUST_r test, each shape rotated on SO(3)", "nearest neighbour", "{synthetic_frame_so3:mean}", "{synthetic_frame_so3:median}", "{synthetic_frame_so3:flip_rate}", "`docs/results/synthetic_frame_so3/`"]
      - ["FAUST_r test, no 3D frame (`--no-intrinsic-frame`)", nearest neighbour, "{synthetic:mean}", "{synthetic:median}", "{synthetic:flip_rate}", "`docs/results/synthetic_stride_faust/`"]
      - ["FAUST_r test, no 3D frame", "+ ZoomOut (`--refine zoomout`)", "{synthetic_zoomout:mean}", "{synthetic_zoomout:median}", "{synthetic_zoomout:flip_rate}", "`docs/results/synthetic_stride_faust_zoomout/`"]
      - ["FAUST_r test, no 3D frame, each shape rotated on SO(3)", nearest neighbour, "{synthetic_so3:mean}", "{synthetic_so3:median}", "{synthetic_so3:flip_rate}", "`docs/results/synthetic_stride_faust_so3/`"]
  faust_r_card:
    file: canon/models/faust_r.md
    header: [map, mean, median, flip rate, geodesics, report]
    rows:
      - ["nearest neighbour", "**{faust_r_frame:mean}**", "{faust_r_frame:median}", "{faust_r_frame:flip_rate}", "{faust_r_frame:geodesics_method}", "`docs/results/faust_r_frame/`"]
      - ["+ ZoomOut (`--refine zoomout`, 20:100:10)", "**{faust_r_frame_zoomout:mean}**", "{faust_r_frame_zoomout:median}", "{faust_r_frame_zoomout:flip_rate}", "{faust_r_frame_zoomout:geodesics_method}", "`docs/results/faust_r_frame_zoomout/`"]
      - ["nearest neighbour, each shape rotated on SO(3) (`--rotate so3`)", "{faust_r_frame_so3:mean}", "{faust_r_frame_so3:median}", "{faust_r_frame_so3:flip_rate}", "{faust_r_frame_so3:geodesics_method}", "`docs/results/faust_r_frame_so3/`"]
      - ["nearest neighbour, each shape turned about y (`--rotate up`)", "{faust_r_frame_up:mean}", "{faust_r_frame_up:median}", "{faust_r_frame_up:flip_rate}", "{faust_r_frame_up:geodesics_method}", "`docs/results/faust_r_frame_up/`"]
      - ["nearest neighbour, point clouds: the vertices without faces (`--points 5000`)", "{faust_r_frame_cloud:mean}", "{faust_r_frame_cloud:median}", "{faust_r_frame_cloud:flip_rate}", "{faust_r_frame_cloud:geodesics_method}", "`docs/results/faust_r_frame_cloud/`"]
      - ["no 3D frame (`--no-intrinsic-frame`): nearest neighbour", "{faust_r_full:mean}", "{faust_r_full:median}", "{faust_r_full:flip_rate}", "{faust_r_full:geodesics_method}", "`docs/results/faust_r_all80/`"]
      - ["no 3D frame: each shape turned about y (`--rotate up`)", "{faust_r_full_up:mean}", "{faust_r_full_up:median}", "{faust_r_full_up:flip_rate}", "{faust_r_full_up:geodesics_method}", "`docs/results/faust_r_all80_up/`"]
  faust_r_euc_card:
    file: canon/models/faust_r_euc.md
    header: [map, mean, median, flip rate, geodesics, report]
    rows:
      - ["nearest neighbour", "**{faust_r_euc_frame:mean}**", "{faust_r_euc_frame:median}", "{faust_r_euc_frame:flip_rate}", "{faust_r_euc_frame:geodesics_method}", "`docs/results/faust_r_euc_frame/`"]
      - ["+ ZoomOut (`--refine zoomout`, 20:100:10)", "**{faust_r_euc_frame_zoomout:mean}**", "{faust_r_euc_frame_zoomout:median}", "{faust_r_euc_frame_zoomout:flip_rate}", "{faust_r_euc_frame_zoomout:geodesics_method}", "`docs/results/faust_r_euc_frame_zoomout/`"]
      - ["nearest neighbour, each shape rotated on SO(3) (`--rotate so3`)", "{faust_r_euc_frame_so3:mean}", "{faust_r_euc_frame_so3:median}", "{faust_r_euc_frame_so3:flip_rate}", "{faust_r_euc_frame_so3:geodesics_method}", "`docs/results/faust_r_euc_frame_so3/`"]
      - ["no 3D frame (`--no-intrinsic-frame`): nearest neighbour", "{faust_r_euc:mean}", "{faust_r_euc:median}", "{faust_r_euc:flip_rate}", "{faust_r_euc:geodesics_method}", "`docs/results/faust_r_euc/`"]
      - ["no 3D frame: + ZoomOut", "{faust_r_euc_zoomout:mean}", "{faust_r_euc_zoomout:median}", "{faust_r_euc_zoomout:flip_rate}", "{faust_r_euc_zoomout:geodesics_method}", "`docs/results/faust_r_euc_zoomout_heat/`"]
      - ["nearest neighbour", "{faust_r_euc_heat:mean}", "{faust_r_euc_heat:median}", "{faust_r_euc_heat:flip_rate}", "{faust_r_euc_heat:geodesics_method}", "`docs/results/faust_r_euc_heat/`"]
      - ["no 3D frame: hub-corrected nearest neighbour (`--search csls`)", "{faust_r_euc_csls:mean}", "{faust_r_euc_csls:median}", "{faust_r_euc_csls:flip_rate}", "{faust_r_euc_csls:geodesics_method}", "`docs/results/faust_r_euc_csls/`"]

  partial_card:
    file: canon/models/shrec16_partial.md
    header: [model, cuts, holes, flip rate, report]
    rows:
      - ["this model (1000 + 2250 steps)", "**{partial_full:by_kind.cuts.mean}**", "**{partial_full:by_kind.holes.mean}**", "{partial_full:all.flip_rate}", "`docs/results/shrec16_partial_long/`"]
      - ["the same, + partial ZoomOut (`--refine partial`, 15:100:5)", "**{partial_refine:by_kind.cuts.mean}**", "**{partial_refine:by_kind.holes.mean}**", "{partial_refine:all.flip_rate}", "`docs/results/shrec16_partial_refine/`"]
      - ["the same, its first 1000 steps", "{partial_full_1000:by_kind.cuts.mean}", "{partial_full_1000:by_kind.holes.mean}", "{partial_full_1000:all.flip_rate}", "`docs/results/shrec16_partial_full/`"]
      - ["Euclidean embedding (λ = γ = 0), 1000 steps", "{partial_euc:by_kind.cuts.mean}", "{partial_euc:by_kind.holes.mean}", "{partial_euc:all.flip_rate}", "`docs/results/shrec16_partial_euc/`"]

  partial_dn_card:
    file: canon/models/shrec16_partial_dn.md
    header: &partial_dn_header [model, cuts, holes, flip rate, report]
    rows: &partial_dn_rows
      - ["this model (2500 steps, step 2000 kept)", "**{partial_dn:by_kind.cuts.mean}**", "**{partial_dn:by_kind.holes.mean}**", "{partial_dn:all.flip_rate}", "`docs/results/shrec16_partial_dn/`"]
      - ["the same, + partial ZoomOut (`--refine partial --zoomout 20:140:5`)", "**{partial_dn_refine:by_kind.cuts.mean}**", "**{partial_dn_refine:by_kind.holes.mean}**", "{partial_dn_refine:all.flip_rate}", "`docs/results/shrec16_partial_dn_refine/`"]
      - ["`shrec16_partial` (PointNet)", "{partial_full:by_kind.cuts.mean}", "{partial_full:by_kind.holes.mean}", "{partial_full:all.flip_rate}", "`docs/results/shrec16_partial_long/`"]
      - ["`shrec16_partial` + partial ZoomOut (15:100:5)", "{partial_refine:by_kind.cuts.mean}", "{partial_refine:by_kind.holes.mean}", "{partial_refine:all.flip_rate}", "`docs/results/shrec16_partial_refine/`"]

  partial_dn_doc:
    file: docs/partial.md
    header: *partial_dn_header
    rows: *partial_dn_rows

  curves_ablation:
    file: docs/results.md
    header: [loss (2500 steps from scratch on 5000 anny humans), λ, γ, "FAUST_r test mean, seed 0", "seed 1", "flip rate (seeds 0 / 1)", the paper (SURREAL → FAUST)]
    rows:
      - ["Euc. Emb.", 0, 0, "{curves_euc_n5000:mean}", "{curves_euc_n5000_s1:mean}", "{curves_euc_n5000:flip_rate} / {curves_euc_n5000_s1:flip_rate}", 12]
      - ["Euc. + comm.", 0, 1, "{curves_euccomm_n5000:mean}", "{curves_euccomm_n5000_s1:mean}", "{curves_euccomm_n5000:flip_rate} / {curves_euccomm_n5000_s1:flip_rate}", 10]
      - ["full", 1, 1, "{curves_full_k50_n5000:mean}", "{curves_full_k50_n5000_s1:mean}", "{curves_full_k50_n5000:flip_rate} / {curves_full_k50_n5000_s1:flip_rate}", 5]
  curves_k:
    file: docs/results.md
    header: [k, 10, 20, 50, 80]
    rows:
      - ["canon (embedding size)", "{curves_full_k10_n5000:mean}", "{curves_full_k20_n5000:mean}", "{curves_full_k50_n5000:mean}", "{curves_full_k80_n5000:mean}"]
      - ["Marin et al. 2020 (basis size; d = 40)", "{curves_marin_k10_n5000:mean}", "{curves_marin_k20_n5000:mean}", "", ""]
  curves_shapes:
    file: docs/results.md
    header: [training shapes, 1000, 3000, 5000]
    rows:
      - ["canon (k = 50)", "{curves_full_k50_n1000:mean}", "{curves_full_k50_n3000:mean}", "{curves_full_k50_n5000:mean}"]
      - ["Marin et al. 2020 (k = 20, d = 40)", "{curves_marin_k20_n1000:mean}", "{curves_marin_k20_n3000:mean}", "{curves_marin_k20_n5000:mean}"]
  curves_points:
    file: docs/results.md
    header: [test points per shape, 500, 1000, 2000, 3000, every vertex (~5000), full meshes at the reference samples (the standard protocol)]
    rows:
      - ["canon (k = 50, 5000 shapes)", "{curves_full_k50_n5000_p500:mean}", "{curves_full_k50_n5000_p1000:mean}", "{curves_full_k50_n5000_p2000:mean}", "{curves_full_k50_n5000_p3000:mean}", "{curves_full_k50_n5000_pall:mean}", "{curves_full_k50_n5000:mean}"]
      - ["Marin et al. 2020", "{curves_marin_k20_n5000_p500:mean}", "{curves_marin_k20_n5000_p1000:mean}", "{curves_marin_k20_n5000_p2000:mean}", "{curves_marin_k20_n5000_p3000:mean}", "{curves_marin_k20_n5000_pall:mean}", "{curves_marin_k20_n5000:mean}"]
      - ["sampling floor (the best map onto the target cloud)", "{curves_full_k50_n5000_p500:sampling_floor_mean_of_pair_means}", "{curves_full_k50_n5000_p1000:sampling_floor_mean_of_pair_means}", "{curves_full_k50_n5000_p2000:sampling_floor_mean_of_pair_means}", "{curves_full_k50_n5000_p3000:sampling_floor_mean_of_pair_means}", "{curves_full_k50_n5000_pall:sampling_floor_mean_of_pair_means}", "0"]
