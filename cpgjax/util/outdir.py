"""Output folders: a command refuses to overwrite an earlier run's files unless told to (``--force``)."""
from __future__ import annotations

import os


def out_refusal(out: str, names, force: bool, hint: str = "") -> str | None:
    """Why a command may not write into the folder ``out`` (None: it may): a file lies in its place, or, unless
    ``force``, it holds files the command writes (``names``; a name ending in ``/`` is a folder) from an earlier
    run, which a new run would overwrite (``hint``: another way out, added to that message)."""
    if os.path.exists(out) and not os.path.isdir(out):
        return f"--out {out!r} is a file; expected a folder (it is created if missing)"
    found = sorted(n for n in names if os.path.exists(os.path.join(out, n.rstrip("/")))) if os.path.isdir(out) else []
    if found and not force:
        return (f"--out {out!r} already holds the results of an earlier run ({', '.join(found[:4])}"
                f"{', ...' if len(found) > 4 else ''}); pass --force to overwrite them, or another --out{hint}")
    return None
