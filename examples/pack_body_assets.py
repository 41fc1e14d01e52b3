"""Regenerate the packaged body assets ``semvol_cli/data/body/`` from ``../shared/body``.

Usage (from the repository root)::

    .venv/bin/python examples/pack_body_assets.py [SHARED_BODY_DIR] [OUT_DIR]

Keeps the body group of the CC0 MakeHuman hm08 base mesh and its joint cubes, the cmu_mb rig
(copied unchanged) and the sparse skinning weights of the kept vertices, in ``body.npz``; then
reads the packed copy back and checks it equals the source.  The CC0 attribution is in
``semvol_cli/data/body/README.md`` (not rewritten here).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from semvol_cli.io.body import PACKAGED_BODY_DIR, RIG_FILE, load_body_assets, save_body_assets

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    src = Path(argv[1]) if len(argv) > 1 else REPO.parent / "shared" / "body"
    out = Path(argv[2]) if len(argv) > 2 else PACKAGED_BODY_DIR
    source = load_body_assets(src)
    path = save_body_assets(source, out, rig_source=src / RIG_FILE)
    packed = load_body_assets(out)
    for field in ("vertices", "base_index", "faces", "regions", "weight_vertex", "weight_bone", "weight_value"):
        if not np.array_equal(getattr(source, field), getattr(packed, field)):
            raise SystemExit(f"packed {field} differs from the source; not a faithful copy")
    total = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    sys.stdout.write(f"wrote {path} ({path.stat().st_size} bytes; folder {total} bytes)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
