"""Write the committed IK problem sets (small copies, fixed seeds) as JSON.

    PYTHONPATH=. python problems/ik/generate.py [--n 100]

The same sets at any size come from ccik.bench.ik_sets.generate(name, N), which is what
`ccik bench ik` uses. Reachable targets are the Allen-model FK of in-limit configurations
(stored as q_true); CRVisToolkit-protocol sets also store the six starts per target.
"""

import argparse
import json
from pathlib import Path

from ccik.bench.ik_sets import SETS, generate, to_json

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    args = ap.parse_args()
    for name in SETS:
        data = to_json(generate(name, args.n))
        path = HERE / f"{name}.json"
        path.write_text(json.dumps(data, separators=(",", ":")))
        print(f"{path.name}: {data['n']} targets, {path.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
