"""The command line's persistent XLA compilation cache (never imports JAX).

A scene's engine takes tens of seconds to compile on a laptop CPU (the
chunk loop, the packing growth and a few hundred small set-up programs),
every time a process starts. XLA can keep what it compiled on disk, keyed by
the compiled program itself with the JAX version, the backend and the XLA
flags, so a second ``jaxdig run`` of the same scene (or its ``--workers``
processes, or a ``--resume``) loads the programs instead of compiling them:
on the tiny scene, a 3-bump run measured 57 s cold and 25 s warm on this
2-core machine (the rest is importing JAX and tracing). A stale entry cannot
be served: a changed program has another key. The key also holds the
folder's path (JAX passes it to XLA's own caches in the compile options),
so a copied folder does not serve a run pointed at the copy.

``jaxdig run`` calls :func:`enable` before it imports the engine. Where the
cache goes, first match wins:

* ``JAX_COMPILATION_CACHE_DIR`` set: JAX's own setting, left as it is;
* ``JAXDIG_COMPILE_CACHE=0`` (or ``off``, ``no``, ``false``): no cache;
* ``JAXDIG_COMPILE_CACHE=/some/folder``: that folder;
* otherwise ``$XDG_CACHE_HOME/jaxdig/xla`` (``~/.cache/jaxdig/xla``).

The folder is bounded to :data:`MAX_BYTES` (least recently used entries go
first; JAX's eviction, which locks the folder with ``filelock``, so the
processes of one run can share it). A folder that cannot be created means
no cache, never a failed run. Library users who want the same call
``jax.config.update("jax_compilation_cache_dir", path)`` themselves.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

ENV = "JAXDIG_COMPILE_CACHE"
OFF = ("0", "off", "no", "false")
#: the cache folder's bound in bytes (a scene's programs take a few MB)
MAX_BYTES = 1 << 30


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/jaxdig/xla``, or ``~/.cache/jaxdig/xla``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxdig" / "xla"


def _stamp_entries(folder: Path) -> None:
    """Give every entry its access stamp. JAX's bounded cache keeps a
    ``KEY-atime`` file beside each ``KEY-cache``; entries written without a
    bound (by a JAX run pointed at the folder without one) have none, and
    JAX's eviction then fails on every later write (measured: a warning per
    program, nothing stored). A stamp of now keeps them until they age."""
    now = time.time_ns().to_bytes(8, "little")
    try:
        for entry in folder.glob("*-cache"):
            stamp = entry.with_name(entry.name[: -len("-cache")] + "-atime")
            if not stamp.exists():
                stamp.write_bytes(now)
    except OSError:
        pass


def enable(bounded: bool = True) -> str | None:
    """Turn the persistent cache on for this process and the processes it
    starts (through the environment, so it must run before JAX is
    imported; after that it sets JAX's configuration directly).

    Args:
      bounded: bound the folder to :data:`MAX_BYTES` with JAX's eviction
        (``jaxdig run``). That eviction locks the folder on every read and
        write, so that no process reads an entry another one is still
        writing, and lists and stats every entry on every write: measured on
        the project's 2-core machine, 450 small programs compiled in 37 s
        bounded against 22-25 s unbounded, and the test suite (a fresh
        folder, ~2,000 entries by its end) 470 s against 604-658 s. Without
        the bound nothing is locked: a process that reads an entry while
        another writes it gets JAX's warning ("Error reading persistent
        compilation cache entry") and compiles the program itself. The test
        suite's temporary folder is unbounded.

    Returns:
      The cache folder in use, or None where it is off or cannot be made.
    """
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    setting = os.environ.get(ENV, "").strip()
    if setting.lower() in OFF:
        return None
    folder = Path(setting).expanduser() if setting else default_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK):
        return None
    values = {
        "JAX_COMPILATION_CACHE_DIR": str(folder),
        # every program, however small: the few hundred sub-second set-up
        # compiles add up to ~10 s a process on this machine
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": 0.0,
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": 0,
    }
    if bounded and importlib.util.find_spec("filelock") is not None:  # JAX's eviction needs it
        values["JAX_COMPILATION_CACHE_MAX_SIZE"] = MAX_BYTES
        _stamp_entries(folder)
    for name, value in values.items():
        os.environ.setdefault(name, str(value))
    if "jax" in sys.modules:
        import jax

        for name, value in values.items():
            # (a value already in the environment wins, as for JAX at import)
            jax.config.update(name.lower(), type(value)(os.environ[name]))
    return str(folder)
