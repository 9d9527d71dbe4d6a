"""pyFM (pip pyfmaps 1.3.1) on the same evenly spaced 20 FAUST_r test pairs as canon's harness
(--max-pairs 20): WKS descriptors, Laplacian and descriptor commutativity, the orientation term,
functional map 30x30, then ZoomOut 30 -> 110. Writes a --maps .npz for python -m canon.evaluate.
usage (from the repository root, in an environment with `pip install pyfmaps==1.3.1`):
    python docs/results/axiomatic_faust/pyfm_20/pyfm_baseline.py DATA OUT_PREFIX 0.1
then python -m canon.evaluate --maps OUT_PREFIX_zoomout.npz --data DATA --out REPORT (the .npz
holds the 20 pairs that --max-pairs 20 selects). Measured: 352.7 s for the 20 pairs at load 4-5 on the 2 cores."""
import sys, time, numpy as np

from data_tools.cache import PreparedDataset
from pyFM.mesh import TriMesh
from pyFM.functional import FunctionalMapping

data, out, w_orient = sys.argv[1], sys.argv[2], float(sys.argv[3])
ds = PreparedDataset(data)
pairs = list(ds.pairs("test"))
pairs = [pairs[i] for i in np.linspace(0, len(pairs) - 1, 20).round().astype(int)]
meshes = {}
def mesh(name):
    if name not in meshes:
        s = ds.shape(name)
        meshes[name] = TriMesh(np.asarray(s.points, float), np.asarray(s.faces), area_normalize=True, center=True)
    return meshes[name]
fm_maps, zo_maps, t0 = {}, {}, time.time()
for x, y in pairs:
    # FunctionalMapping(mesh1, mesh2).get_p2p() is mesh2 -> mesh1, so mesh1 = Y, mesh2 = X gives
    # canon's direction map_xy[i] = j (x_i -> y_j)
    fm = FunctionalMapping(mesh(y), mesh(x))
    fm.preprocess(n_descr=100, descr_type="WKS", subsample_step=5, k_process=150)
    fm.fit(K=(30, 30), w_descr=1e0, w_lap=1e-2, w_dcomm=1e-1, w_orient=w_orient)
    fm_maps[f"{x}__{y}"] = fm.get_p2p(n_jobs=1)
    zo = fm.zoomout_refine(nit=16, step=5)
    zo_maps[f"{x}__{y}"] = fm.get_p2p(FM=zo, n_jobs=1)
    print(x, y, f"{time.time()-t0:.1f}s", flush=True)
np.savez_compressed(out + "_fmap.npz", **fm_maps)
np.savez_compressed(out + "_zoomout.npz", **zo_maps)
print(f"{len(pairs)} pairs in {time.time()-t0:.1f} s")
