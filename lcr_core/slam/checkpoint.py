"""The `resume=true` checkpoint: numpy arrays and JSON, never a pickle, so loading one runs no code.

One file, `output_dir/state/checkpoint.npz`, written atomically (the old file or the complete new
one): a zip of `.npy` arrays plus a `checkpoint.json` member with the format, the config identity,
the progress and the state tree. In that tree every array is a reference `{"$array": name}` to a
member. Components give their state through `state_dict()` / `load_state_dict(state)`
(lcr_core.interfaces.Stateful); keyframe scans are never in it (the dataset gives them back), so it
grows by about 0.3 kB per scan and a few kB per keyframe (poses, covariances, descriptors, factors).
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from lcr_core.errors import DataError, PluginError
from lcr_core.io import NpzError, atomic_write_bytes, load_npz

FORMAT, VERSION = "lcr-slam-checkpoint", 4
MEMBER = "checkpoint.json"
_REF = "$array"


def has_state(component) -> bool:
    return callable(getattr(component, "state_dict", None)) and callable(getattr(component, "load_state_dict", None))


def describe(where: str, component) -> str:
    cls = type(component)
    return f"{where} ({cls.__module__}.{cls.__qualname__})"


def stateless_message(where: str, component) -> str:
    return (f"{describe(where, component)} has no state_dict()/load_state_dict(), so it cannot be "
            "checkpointed")


# ---- the state tree: JSON with array references ----------------------------------------------------
def encode(tree, arrays: dict[str, np.ndarray], path: str = "state"):
    """`tree` as JSON values, its arrays moved into `arrays` under their path in the tree."""
    if isinstance(tree, np.ndarray):
        if tree.dtype.hasobject:
            raise PluginError(f"checkpoint: {path} is an object array; a state holds plain numbers only")
        arrays[path] = np.ascontiguousarray(tree)
        return {_REF: path}
    if isinstance(tree, np.generic):
        return tree.item()
    if tree is None or isinstance(tree, bool | int | float | str):
        return tree
    if isinstance(tree, dict):
        bad = [k for k in tree if not isinstance(k, str) or k == _REF]
        if bad:
            raise PluginError(f"checkpoint: {path} has key {bad[0]!r}; state keys are strings (not {_REF!r})")
        return {k: encode(v, arrays, f"{path}.{k}") for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [encode(v, arrays, f"{path}.{i}") for i, v in enumerate(tree)]
    raise PluginError(f"checkpoint: {path} is a {type(tree).__name__}; a state holds numpy arrays and "
                      "JSON values (dict, list, str, number, bool, None) only")


def decode(tree, arrays: dict[str, np.ndarray]):
    if isinstance(tree, dict):
        if set(tree) == {_REF}:
            if tree[_REF] not in arrays:
                raise KeyError(f"array {tree[_REF]!r}")
            return arrays[tree[_REF]]
        return {k: decode(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list):
        return [decode(v, arrays) for v in tree]
    return tree


# ---- records (dataclasses) as columns ---------------------------------------------------------------
def columns(records: list, cls, skip: tuple[str, ...] = ()) -> dict:
    """A list of dataclass records as one column per field but `skip`: numbers as 1-D arrays, arrays
    stacked (None rows listed apart), anything else as a JSON list. Thousands of records stay a few
    members."""
    out: dict = {"n": len(records), "fields": {}}
    if not records:
        return out
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        values = [getattr(r, f.name) for r in records]
        none = [i for i, v in enumerate(values) if v is None]
        arrays = [v for v in values if isinstance(v, np.ndarray)]
        if arrays and len(arrays) + len(none) == len(values) and len({a.shape for a in arrays}) == 1:
            fill = np.full(arrays[0].shape, np.nan, np.result_type(arrays[0], np.float64)) if none else None
            stack = np.stack([v if v is not None else fill for v in values])
            out["fields"][f.name] = {"stack": stack, "none": none}
            continue
        if all(isinstance(v, bool | int | float | np.bool_ | np.integer | np.floating) for v in values):
            out["fields"][f.name] = {"numbers": np.asarray(values)}
            continue
        out["fields"][f.name] = {"list": values}
    return out


def rows(table: dict, cls, **fixed) -> list:
    """The records `columns` gave; `fixed`: values of the skipped fields."""
    n = int(table["n"])
    fields: dict[str, list] = {}
    for name, column in table.get("fields", {}).items():
        if "stack" in column:
            none = set(column["none"])
            values = [None if i in none else np.array(a) for i, a in enumerate(column["stack"])]
        elif "numbers" in column:
            values = [v.item() for v in column["numbers"]]
        else:
            values = list(column["list"])
        if len(values) != n:
            raise ValueError(f"column {name!r} has {len(values)} rows for {n} records")
        fields[name] = values
    return [cls(**{name: values[i] for name, values in fields.items()}, **fixed) for i in range(n)]


def stack(matrices: list, shape: tuple) -> np.ndarray:
    """(N, *shape) float64 of a list of equal-shape arrays (also when the list is empty)."""
    return np.array(matrices, dtype=np.float64).reshape(-1, *shape)


def optional(value) -> np.ndarray | None:
    return None if value is None else np.asarray(value)


# ---- the file -----------------------------------------------------------------------------------------
def save(path: str | Path, meta: dict, state: dict) -> None:
    """Write `meta` (JSON values) and the state tree to `path`, atomically."""
    arrays: dict[str, np.ndarray] = {}
    document = {"format": FORMAT, "version": VERSION, **meta, "state": encode(state, arrays)}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with zipfile.ZipFile(buf, "a") as archive:
        archive.writestr(MEMBER, json.dumps(document))
    atomic_write_bytes(path, buf.getvalue())


def _pickle_refused(path: Path) -> DataError:
    return DataError(f"{path}: holds a pickle (an object array or pickled data); a checkpoint holds plain "
                     "numbers and JSON only, and loading one runs no code; delete it to start over")


def read(path: str | Path) -> dict:
    """The checkpoint's JSON document (format and version not checked yet) with its arrays, as
    `{"document": ..., "arrays": ...}`. Only np.load(allow_pickle=False) and json.loads."""
    path = Path(path)
    try:
        arrays = load_npz(path)
    except NpzError as exc:
        if exc.kind == "pickle":
            raise _pickle_refused(path) from None
        if exc.kind == "not_npz":
            raise DataError(f"{path}: not an {FORMAT} file; delete it to start over") from None
        raise DataError(f"{path}: corrupt checkpoint, truncated or damaged ({exc.detail}); delete it to start "
                        "over") from None
    if MEMBER not in arrays:
        raise DataError(f"{path}: not an {FORMAT} file (no {MEMBER}); delete it to start over")
    text = arrays.pop(MEMBER)
    try:
        document = json.loads(text if isinstance(text, bytes) else bytes(text))
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
        raise DataError(f"{path}: corrupt checkpoint ({MEMBER}: {exc}); delete it to start over") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise DataError(f"{path}: not an {FORMAT} file; delete it to start over")
    return {"document": document, "arrays": arrays}


def state_of(path: str | Path, loaded: dict) -> dict:
    """The state tree of a `read` checkpoint, its array references resolved."""
    try:
        return decode(loaded["document"].get("state", {}), loaded["arrays"])
    except KeyError as exc:
        raise DataError(f"{path}: corrupt checkpoint (no {exc.args[0]}); delete it to start over") from None
