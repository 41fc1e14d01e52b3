"""Write the pin of `semvol demo`'s output that ``tests/cli/test_cli.py`` compares every demo with.

The demo is deterministic (bit-identical joints with 1 or 2 threads): a refactoring must leave its
joints within 1e-6 m and every mesh's vertex count as they are. Run this only when a change is meant
to move them (a new shipped model, another mesher), and say so in the commit:

    semvol demo -o /tmp/demo && python tools/pin_demo.py /tmp/demo
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from semvol_cli.io.joints_csv import read_joints_csv

PIN = Path(__file__).resolve().parents[1] / "tests" / "cli" / "demo_pin.json"
MESH_FOLDERS = ("meshes_2cams", "meshes_body", "meshes_refined")


def vertex_counts(folder: Path) -> list[int]:
    """The number of ``v`` lines of each OBJ file of ``folder``, in name order."""
    files = sorted(folder.glob("*.obj"))
    return [sum(1 for line in f.read_text().splitlines() if line.startswith("v ")) for f in files]


def demo_pin(demo: Path) -> dict:
    """The joints (frames, 26, 3; metres, 7 decimals) and the meshes' vertex counts of a demo folder."""
    frames, joints = read_joints_csv(demo / "joints.csv")
    rounded = [[[round(float(v), 7) for v in j] for j in frame] for frame in joints]
    return {"frames": [int(f) for f in frames], "joints": rounded,
            "vertices": {name: vertex_counts(demo / name) for name in MESH_FOLDERS}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demo", type=Path, help="a `semvol demo` output folder")
    args = ap.parse_args()
    PIN.write_text(json.dumps(demo_pin(args.demo)) + "\n")
    print(f"wrote {PIN}")


if __name__ == "__main__":
    main()
