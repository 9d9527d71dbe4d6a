"""The SHREC'16 partial model on its val split (8 cuts, 8 holes), maps read by nearest
neighbours and by CSLS (k = 30 and 10): the measurement behind "full shapes only".

    python docs/results/csls_val/partial_val.py DATA      # DATA: a `prepare shrec16` folder

Prints the partial measure's table rows (cuts, holes, all) for each search.
"""
import sys

from canon.api import load_model, shape_matcher
from canon.partial_eval import evaluate_partial


def main(data):
    model = load_model("checkpoints/shrec16_partial.pt")
    for search, k in [("nn", 30), ("csls", 30), ("csls", 10)]:
        r = evaluate_partial(data, "val", map_fn=shape_matcher(model, search, k), progress=False)
        rows = [line for line in r.table().splitlines() if line.startswith(("cuts ", "holes ", "all"))]
        print(f"{search} k={k}\n" + "\n".join(rows), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
