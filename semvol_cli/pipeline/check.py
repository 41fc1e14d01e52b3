"""``semvol check``: stores verified against the checksums their stage recorded when it completed them.

:func:`check_store` opens a store as a stage would (its kind, format, completion, metadata, chunk files
and sizes: :func:`~semvol_cli.io.stores.open_store`), then reads every chunk file and compares its
CRC-32 with the manifest (:func:`~semvol_cli.io.manifest.verify_checksums`). A store of a semvol
before checksums is verified by its chunk counts only, with a warning.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from semvol_cli.errors import StoreError
from semvol_cli.io.manifest import has_checksums, verify_checksums
from semvol_cli.io.schema import StoreMeta
from semvol_cli.io.stores import STAGE_COMMANDS, open_store, semvol_attrs

__all__ = ["StoreCheck", "check_store"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class StoreCheck:
    """What :func:`check_store` found.

    ``problem`` is None for a whole store, else one line naming the store, what is damaged and the stage
    command to rerun; ``verified`` counts the chunk files whose checksum matched.
    """

    path: Path
    stage: str | None
    verified: int
    checksums: bool
    problem: str | None

    @property
    def ok(self) -> bool:
        return self.problem is None


def check_store(path: Path) -> StoreCheck:
    """Verify one store (module notes); never raises for a damaged or foreign store, it says so in ``problem``."""
    path = Path(path)
    try:
        group = open_store(path, stage=tuple(STAGE_COMMANDS))
    except (StoreError, FileNotFoundError) as exc:
        return StoreCheck(path=path, stage=None, verified=0, checksums=False, problem=str(exc).splitlines()[0])
    block = semvol_attrs(group)
    meta = StoreMeta.from_attrs(block, path=path)  # the keys every store has: its stage's own are not checked here
    stage = str(block["stage"])
    command, manifest = STAGE_COMMANDS[stage], meta.manifest
    made_by = meta.software or "an older semvol"
    if manifest is None:
        log.warning("%s records no chunk manifest (made by %s): nothing to verify beyond its arrays", path, made_by)
        return StoreCheck(path=path, stage=stage, verified=0, checksums=False, problem=None)
    checksums = has_checksums(manifest)
    if not checksums:
        log.warning("%s records no checksums (made by %s): verified its chunk counts only; rerun `%s` to make one "
                    "that records them", path, made_by, command)
    damage, verified = verify_checksums(path, manifest)
    problem = None
    if damage is not None:
        problem = f"{path} is damaged: {damage.describe()}; rerun the stage that made it (`{command}`)"
    return StoreCheck(path=path, stage=stage, verified=verified, checksums=checksums, problem=problem)
