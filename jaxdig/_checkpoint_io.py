"""Files written atomically and durably, and the engine's checkpoints
(NumPy only: no JAX, no xarray).

A file is written under a temporary name beside its target, flushed to
disk and renamed over it (:func:`atomic_write`), so a crash leaves the old
file or the new one, never a mixture. A checkpoint is an ``.npz`` of named
arrays with a JSON header (:func:`save_checkpoint`, :func:`load_checkpoint`);
:func:`load_run_checkpoints` reads the files of one run.
"""

from __future__ import annotations

import json
import os
import secrets
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jaxdig.errors import JaxdigError

#: Version of the checkpoint layout.
CHECKPOINT_VERSION = 2  # 2: the relaxation state carries the hybrid phase


def atomic_write(path: Path, what: str, write) -> Path:
    """Run ``write(tmp)`` on a temporary file beside ``path``, then rename it
    over ``path``; on any failure remove the temporary file, leave ``path``
    as it was, and turn OS errors into one-line :class:`JaxdigError`."""
    tmp = _temp_file(path, what)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        _remove_quietly(tmp)
        if isinstance(exc, OSError):
            raise JaxdigError(f"{path}: cannot write {what} ({reason(exc)})") from None
        raise
    _fsync_dir(path.parent)
    return path



# --------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------

_META_KEY = "__jaxdig_checkpoint__"


def save_checkpoint(path: str | os.PathLike, arrays: Mapping[str, np.ndarray],
                    meta: Mapping[str, Any]) -> Path:
    """Write the engine's state as an ``.npz`` file, atomically and durably.

    The file is written under a temporary name in the same directory,
    flushed to disk (fsync) and renamed over ``path``, so a crash leaves either
    the previous checkpoint or the new one, never a mixture. No pickles: the
    arrays must have numeric, boolean or string dtypes.

    Args:
      path: the checkpoint file (written exactly there; no ``.npz`` is added).
      arrays: named arrays; names must not start with ``__`` or hold ``/``.
      meta: JSON-serialisable metadata (scene, seed, progress...).

    Returns:
      ``path`` as a :class:`~pathlib.Path`.

    Raises:
      ValueError: a bad array name, an object array, or meta not JSON-able.
      JaxdigError: the directory is missing or not writable, or the disk is
        full; one line that names ``path``.
    """
    path = Path(path)
    payload: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not name or name.startswith("__") or "/" in name:
            raise ValueError(f"checkpoint array name {name!r}: must be a non-empty string, "
                             f"without '/' and not starting with '__'")
        a = np.asarray(value)
        if a.dtype.hasobject:
            raise ValueError(f"checkpoint array {name!r}: object dtype cannot be saved "
                             f"without pickling")
        payload[name] = a
    try:
        text = json.dumps({"jaxdig_kind": "checkpoint", "version": CHECKPOINT_VERSION,
                           "meta": dict(meta)})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint meta is not JSON-serialisable ({exc})") from None
    payload[_META_KEY] = np.array(text)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
            f.flush()
            os.fsync(f.fileno())

    return atomic_write(path, "checkpoint", write)


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Returns:
      ``(arrays, meta)``: the named arrays, in memory, and the metadata.

    Raises:
      JaxdigError: the file is missing, truncated, corrupt or not a jaxdig
        checkpoint; one line that names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise JaxdigError(f"{path}: no such checkpoint file")
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as exc:
        raise JaxdigError(f"{path}: cannot read checkpoint ({reason(exc)})") from None
    if magic != b"PK\x03\x04":  # every .npz is a zip archive
        raise JaxdigError(f"{path}: not a jaxdig checkpoint ("
                          f"{'an empty file' if not magic else 'not an .npz file'})")
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise JaxdigError(f"{path}: not a jaxdig checkpoint (a single array, not an .npz file)")
        with npz:
            if _META_KEY not in npz.files:
                raise JaxdigError(f"{path}: not a jaxdig checkpoint (no metadata entry)")
            header = json.loads(str(npz[_META_KEY][()]))
            arrays = {name: npz[name] for name in npz.files if name != _META_KEY}
    except JaxdigError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise JaxdigError(f"{path}: corrupt or truncated checkpoint ({reason(exc)})") from None
    if not isinstance(header, dict) or header.get("jaxdig_kind") != "checkpoint":
        raise JaxdigError(f"{path}: not a jaxdig checkpoint (bad metadata entry)")
    if header.get("version") != CHECKPOINT_VERSION:
        raise JaxdigError(f"{path}: checkpoint version {header.get('version')!r} is not "
                          f"readable by this jaxdig (reads {CHECKPOINT_VERSION})")
    meta = header.get("meta", {})
    if not isinstance(meta, dict):
        raise JaxdigError(f"{path}: not a jaxdig checkpoint (its metadata is not a table)")
    return arrays, meta


#: the metadata every checkpoint of a jaxdig run holds
RUN_CHECKPOINT_KEYS = ("scene", "seed", "indices", "capacity", "chunks", "wall_time")


def load_run_checkpoints(paths: Sequence[str | os.PathLike]) -> list[tuple[Path, dict, dict]]:
    """Read the checkpoints of one run (:func:`load_checkpoint` each):
    ``(path, arrays, meta)`` per file.

    Raises:
      JaxdigError: a file is not a checkpoint of a jaxdig run, or the files
        are of different runs (scene or seed), or two hold one realisation;
        one line that names the file.
    """
    out, seen = [], set()
    for path in map(Path, paths):
        arrays, meta = load_checkpoint(path)
        missing = [k for k in RUN_CHECKPOINT_KEYS if k not in meta]
        if missing:
            raise JaxdigError(f"{path}: not a checkpoint of jaxdig run (no {missing[0]!r} entry)")
        indices = meta["indices"]
        if not isinstance(indices, list) or not all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in indices):
            raise JaxdigError(f"{path}: not a checkpoint of jaxdig run (its 'indices' entry is "
                              f"not a list of realisation indices)")
        if out and (meta["scene"] != out[0][2]["scene"] or meta["seed"] != out[0][2]["seed"]):
            raise JaxdigError(f"{path}: checkpoint of another run than {out[0][0]} (scene or "
                              f"seed differ)")
        if seen & set(indices):
            raise JaxdigError(f"{path}: holds a realisation that another checkpoint holds too")
        seen |= set(indices)
        out.append((path, arrays, meta))
    return out


# --------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------

def _temp_file(path: Path, what: str) -> Path:
    """Create an empty temporary file next to ``path`` (mode from the umask)."""
    directory = path.parent
    tmp = directory / f".{path.name}.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:
        raise JaxdigError(f"{path}: cannot write {what}: directory {str(directory) or '.'} "
                          f"is not writable ({reason(exc)})") from None
    os.close(fd)
    return tmp


def _remove_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable; not every platform or filesystem allows it."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def reason(exc: BaseException) -> str:
    """An OS error's reason, on one line."""
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return " ".join(str(text).split())
