"""Atomic output files: a file is either the old version or the complete new one, never half. And
the one reader of our .npz files (maps, checkpoints), which never unpickles."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from lcr_core.errors import DataError


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes, durable: bool = True) -> None:
    """`durable=False` skips the fsync: for scratch files that a crash may lose (spilled scans)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


class NpzError(DataError):
    """Why an .npz file was not read. `kind`: "pickle" (it holds an object array or pickled data,
    which is never loaded, so no code ran), "not_npz" (a file of another kind) or "damaged"
    (truncated or corrupt); the message is the cause alone, for the caller to name its file."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind, self.detail = kind, detail


def load_npz(path: str | Path) -> dict[str, Any]:
    """Every member of an .npz file, with np.load(allow_pickle=False): the arrays, and the raw bytes of
    a member that is no .npy (a JSON document kept beside them). Any fault is an NpzError."""
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise NpzError("not_npz", "a single array, not an .npz archive")
        with npz:
            return {name: npz[name] for name in npz.files}
    except ValueError as exc:  # numpy's only signal that it refused a pickle
        if "pickle" in str(exc) or "Object arrays" in str(exc):
            raise NpzError("pickle", str(exc)) from None
        raise NpzError("damaged", str(exc)) from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise NpzError("damaged", f"{type(exc).__name__}: {exc}") from None
