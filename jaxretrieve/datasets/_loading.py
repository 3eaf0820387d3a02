"""Reading datasets back: `verify`, `load_table`, `load`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..scene._scene import (
    SceneBatch,
)
from ._manifest import (
    _embedded_problems,
    _open_dir,
    _sha256_file,
    _shards,
)
from ._schema import (
    _SHARD_RE,
    CARD_NAME,
    DATA_DIR,
    MANIFEST_NAME,
    _pa,
)


def verify(path: str | os.PathLike) -> list[str]:
    """Re-checks a dataset folder: every shard present, row counts and sha256 as in the manifest.

    Returns:
        The problems found, one line each (empty when the dataset is complete and intact).

    Raises:
        ValueError: `path` is not a dataset folder (no folder, no or unreadable manifest).
    """
    _, pq = _pa()
    out, man = _open_dir(path)
    p = man["parameters"]
    plan = _shards(p["n_objects"], int(p["count"]), int(p["shard_size"]))
    listed = {s["file"]: s for s in man["shards"]}
    problems = []
    if not man.get("complete"):
        problems.append(
            f"{MANIFEST_NAME}: the run is not complete "
            f"({len(listed)} of {len(plan)} shards); rerun the command to resume"
        )
    for s in plan:
        entry = listed.get(s.file)
        path_s = out / s.file
        if entry is None:
            if man.get("complete"):
                problems.append(f"{s.file}: missing from the manifest")
            continue
        if not path_s.is_file():
            problems.append(f"{s.file}: missing shard (file not found)")
            continue
        if int(entry["rows"]) != s.rows:
            problems.append(
                f"{s.file}: row count mismatch: manifest says {entry['rows']}, "
                f"the parameters give {s.rows}"
            )
        try:
            pf = pq.ParquetFile(path_s)
            rows = pf.metadata.num_rows
            problems += _embedded_problems(pf, s, p)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a problem to report
            problems.append(f"{s.file}: unreadable Parquet ({type(exc).__name__}: {exc})")
            rows = None
        if rows is not None and rows != int(entry["rows"]):
            problems.append(
                f"{s.file}: row count mismatch: file has {rows}, manifest says {entry['rows']}"
            )
        digest = _sha256_file(path_s)
        if digest != entry["sha256"]:
            problems.append(
                f"{s.file}: checksum mismatch (sha256 {digest} != manifest {entry['sha256']})"
            )
    expected = {s.file for s in plan}
    for f in sorted(listed):
        if f not in expected:
            problems.append(f"{f}: listed in the manifest but not a shard of its parameters")
    data = out / DATA_DIR
    # Readers of the folder take every (non-hidden) file under data/: only shards belong there.
    for f in sorted(x.name for x in data.iterdir()) if data.is_dir() else []:
        if f.startswith(".") or f"{DATA_DIR}/{f}" in expected:
            continue
        what = "shard file (not in the manifest's parameters)" if _SHARD_RE.match(f) else "file"
        problems.append(
            f"{DATA_DIR}/{f}: unexpected {what}; readers of {DATA_DIR}/ would read it too"
        )
    if not (out / CARD_NAME).is_file():
        problems.append(f"{CARD_NAME}: missing dataset card; rerun the command to restore it")
    elif (digest := _sha256_file(out / CARD_NAME)) != man["card_sha256"]:
        problems.append(
            f"{CARD_NAME}: checksum mismatch (sha256 {digest} != manifest {man['card_sha256']}); "
            "rerun the command to restore it"
        )
    return problems


def _checked(path) -> tuple[Path, dict]:
    out, man = _open_dir(path)
    problems = verify(out)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ValueError(
            f"{out}: dataset does not verify: {problems[0]}{more}; see `jaxretrieve dataset verify`"
        )
    return out, man


def load_table(path: str | os.PathLike, columns: Sequence[str] | None = None):
    """All rows of a verified dataset as one `pyarrow.Table`, shards in manifest order."""
    pa, pq = _pa()
    out, man = _checked(path)
    tables = [
        pq.read_table(out / s["file"], columns=None if columns is None else list(columns))
        for s in man["shards"]
    ]
    return pa.concat_tables(tables)


def load(path: str | os.PathLike) -> SceneBatch:
    """The scenes of a verified dataset as one `SceneBatch` (shards in manifest order).

    Scenes with fewer objects than the largest N are padded (valid False, zeros), as
    `sample_scenes(..., max_objects=M)` pads them. Raises `ValueError` if `verify` finds problems.
    """
    _, pq = _pa()
    out, man = _checked(path)
    cols = ["n_objects", "shelf_size", "robot_xy", "camera_xyz", "xy", "radius", "height", "target"]
    shards = man["shards"]
    if not shards:
        raise ValueError(f"{out}: the dataset has no shards")
    m = max(int(s["n_objects"]) for s in shards)
    parts: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "shelf_size",
            "robot_xy",
            "camera_xyz",
            "xy",
            "radius",
            "height",
            "valid",
            "target",
        )
    }
    for s in shards:
        t = pq.read_table(out / s["file"], columns=cols)
        b, n = t.num_rows, int(s["n_objects"])

        def values(name, per_row, t=t, b=b, f=s["file"]):
            arr = t.column(name).combine_chunks()
            flat = np.asarray(arr.flatten().to_numpy(zero_copy_only=False), np.float32)
            if flat.size != b * per_row:
                raise ValueError(f"{f}: column {name!r}: expected {per_row} values per row")
            return flat.reshape(b, per_row)

        pad = ((0, 0), (0, m - n))
        parts["shelf_size"].append(values("shelf_size", 3))
        parts["robot_xy"].append(values("robot_xy", 2))
        parts["camera_xyz"].append(values("camera_xyz", 3))
        parts["xy"].append(np.pad(values("xy", 2 * n).reshape(b, n, 2), pad + ((0, 0),)))
        parts["radius"].append(np.pad(values("radius", n), pad))
        parts["height"].append(np.pad(values("height", n), pad))
        parts["valid"].append(np.broadcast_to(np.arange(m) < n, (b, m)))
        parts["target"].append(t.column("target").to_numpy().astype(np.int32))
    return SceneBatch(**{k: jnp.asarray(np.concatenate(v)) for k, v in parts.items()})
