"""Output folders that cannot mix runs: every result is written to a fresh folder that replaces ``out`` whole.

:func:`run_folder` gives the writer a new hidden folder beside ``out`` (``.{name}.partial-…``); when every file
is written it adds ``manifest.json`` — the run's files with their SHA-256 and sizes, the command line, the
versions and the seeds — and only then moves the folder into place. An interrupted or failed write leaves
``out`` as it was (the partial folder is removed), so a ``grasp.json`` never sits beside another run's
``metrics.json``.

``out`` may be new, empty, or an earlier run's folder (it has a ``manifest.json`` and nothing it does not
list): that run is replaced as a whole. A folder holding anything else is refused (:func:`check_out`), before
the work starts when the command line calls it first.
"""

from __future__ import annotations

import contextvars
import datetime as _dt
import hashlib
import json
import os
import platform
import shlex
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from graspmoduli.errors import InvalidArgumentError

__all__ = ["MANIFEST", "MANIFEST_FORMAT", "check_out", "run_command", "run_folder"]

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "graspmoduli.run"
#: the command line recorded in manifests and grasp files (the CLI sets it; default: this process's argv)
run_command: contextvars.ContextVar[str | None] = contextvars.ContextVar("graspmoduli_run_command", default=None)


def current_command() -> str:
    """The command being run: the CLI's (``graspmoduli plan …``), else this process's ``sys.argv``."""
    return run_command.get() or shlex.join([Path(sys.executable).name, *sys.argv])


def _listed(folder: Path) -> set[str] | None:
    """The files an earlier run's manifest lists (with the manifest), or None if there is no readable one."""
    try:
        rec = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != MANIFEST_FORMAT or not isinstance(rec.get("files"), dict):
        return None
    return {*rec["files"], MANIFEST}


def check_out(out: str | Path) -> Path:
    """Raise :class:`InvalidArgumentError` unless ``out`` can take a run: new, empty, or an earlier run's folder
    holding only the files its manifest lists."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InvalidArgumentError(f"output folder {str(out)!r} is a file")
    if not out.exists():
        return out
    try:
        entries = {p.name for p in out.iterdir()}
    except OSError as exc:
        raise InvalidArgumentError(f"cannot read output folder {str(out)!r}: {exc.strerror}") from exc
    if not entries:
        return out
    listed = _listed(out)
    if listed is None:
        some = ", ".join(sorted(entries)[:3]) + (", …" if len(entries) > 3 else "")
        raise InvalidArgumentError(f"output folder {str(out)!r} holds files graspmoduli did not write ({some}); "
                                   "choose a new or empty folder")
    foreign = sorted(entries - listed)
    if foreign:
        raise InvalidArgumentError(f"output folder {str(out)!r} holds an earlier run and files it did not write "
                                   f"({', '.join(foreign[:3])}); move them or choose another folder")
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _versions() -> dict[str, str]:
    from graspmoduli import __version__

    v = {"graspmoduli": __version__, "python": platform.python_version()}
    for mod in ("numpy", "torch", "trimesh", "mujoco", "gpytorch", "scipy"):
        m = sys.modules.get(mod)
        if m is not None and hasattr(m, "__version__"):
            v[mod] = str(m.__version__)
    return v


def write_manifest(folder: Path, *, kind: str, seeds: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write ``manifest.json`` listing every file in ``folder`` (recursively) with its hash and size."""
    files = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            files[p.relative_to(folder).as_posix()] = {"sha256": _sha256(p), "bytes": p.stat().st_size}
    rec = {"format": MANIFEST_FORMAT, "format_version": 1, "result": kind, "command": current_command(),
           "cwd": os.getcwd(), "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "versions": _versions(), "seeds": seeds or {}, "files": files}
    (folder / MANIFEST).write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    return rec


@contextmanager
def run_folder(out: str | Path, *, kind: str, seeds: dict[str, Any] | None = None) -> Iterator[Path]:
    """Write a run into a fresh folder that replaces ``out`` when the block completes (module docstring).

    Raises:
        InvalidArgumentError: ``out`` holds files no earlier run wrote, or cannot be written.
    """
    out = check_out(out)
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the run's folder gets the usual permissions
    except OSError as exc:
        raise InvalidArgumentError(f"cannot write output folder {str(out)!r}: {exc.strerror}") from exc
    try:
        yield tmp
        write_manifest(tmp, kind=kind, seeds=seeds)
        check_out(out)  # nothing foreign appeared meanwhile
        old = None
        if out.exists():
            old = parent / f".{out.name}.old-{os.getpid()}"
            out.rename(old)
        tmp.rename(out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        raise InvalidArgumentError(f"cannot write output folder {str(out)!r}: {exc.strerror or exc}") from exc
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
