"""``semvol check``: verify stores against the checksums recorded when they were made."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import handle_errors


def register(app: typer.Typer) -> None:
    app.command("check")(check)


@handle_errors
def check(
    stores: Annotated[list[Path], typer.Argument(metavar="STORE", help="Stores made by semvol (mattes, labels, PVH, "
                                                 "result).")],
) -> None:
    """Read every chunk of each store and compare it with the checksum its stage recorded; print OK or the
    first damaged chunk per store, and exit 1 if any is damaged."""
    from semvol_cli.errors import StoreError
    from semvol_cli.pipeline.check import check_store

    found = [check_store(p) for p in stores]
    for c in found:
        verified = f"{c.verified} chunk file(s) verified" if c.checksums else "chunk counts verified (no checksums)"
        typer.echo(f"{c.path}: OK ({c.stage} store, {verified})" if c.ok else f"{c.path}: DAMAGED")
    bad = [c for c in found if not c.ok]
    if bad:
        more = f" ({len(bad) - 1} more store(s) damaged, listed above)" if len(bad) > 1 else ""
        raise StoreError(f"{bad[0].problem}{more}")
