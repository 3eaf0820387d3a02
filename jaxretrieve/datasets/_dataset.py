"""Datasets: retrieval problems with their T-graphs and task-level plans, as sharded Parquet.

Layout of a dataset folder DIR (DESIGN.md, "Files"):

    DIR/manifest.json                   format "jaxretrieve.dataset/2", parameters, schema,
                                        shards (paths relative to DIR, rows, sha256)
    DIR/README.md                       dataset card: YAML header with the Hugging Face
                                        `configs` / `data_files` of the shards, then the schema
    DIR/data/n{N}-shard{k:05d}.parquet  scenes [k * shard_size, (k + 1) * shard_size) of the
                                        seed with N objects

Only Parquet files live under DIR/data/, so every reader takes the folder with one standard
call and no custom code: `pyarrow.dataset.dataset("DIR/data")`, `pandas.read_parquet("DIR/data")`,
`polars.read_parquet("DIR/data/*.parquet")` and `datasets.load_dataset("DIR")` (the card's
YAML header names the files; one config per N as well when there are several). Format 1 (shards
beside manifest.json) is refused with a message: regenerate such a folder.

One row per instance (scene). Scene `index` of a seed is `sample_scenes(seed, 1, N,
start_index=index)`: it depends only on (seed, index), so shards are independent, can be made on
any machine in any order, and any row can be regenerated alone. Every column is documented in
`COLUMNS` / `schema()` (and in the manifest); lengths in metres in the shelf frame, indices are
object slots 0..N-1 of the scene (the robot node of the T-graph is N).

T-graph bits (`tgraph_bits`): the (N+1) x (N+1) adjacency of the initial scene (all objects, the
`vfh` rule with the dataset's robot size and safety margin unless the parameters say otherwise),
node N = the robot; its strict upper triangle read row-major, (0,1), (0,2), ..., (0,N), (1,2), ...,
(N-1,N), packed with `np.packbits` (first bit = most significant bit of byte 0, zero padding at
the end): N (N + 1) / 2 bits, ceil(N (N + 1) / 16) bytes. `unpack_tgraph(bits, N)` undoes it.

Files are deterministic: the same parameters give byte-identical shards, card and manifest
on any worker count, backend, batch size and device count (same package and pyarrow versions),
because every row is a function of (seed, index) and the Parquet writer options are fixed
(`PARQUET_OPTIONS`). Each shard is written to a temporary (hidden, `.tmp`) file in DIR/data,
fsynced and renamed; the manifest is rewritten (atomically) after every finished shard and says
`complete: true` at the end. A rerun of the same command skips shards whose file matches the
manifest's sha256 and redoes the others.

The kernels of a batch (sampling, initial T-graph, the task-level plans of every run) run on a
1-D mesh over the local devices (`jaxretrieve._sharding`): each device takes a block of the
batch, with no host round trip between the kernels; the results come to the host once per batch.

pyarrow (and rich, for the progress bar; ray for `backend="ray"`) are imported on first use, so
`import jaxretrieve` stays light; nothing here imports mujoco, ompl, mink or ray unless asked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

from .._util import Progress, atomic_write
from ..geometry._tgraph import resolve_tgraph_settings, tgraph_kernel
from ..planning import _sharding
from ..planning._batched import REPLANNED, SEARCHED, default_slots, plan_batch
from ..planning._kernels import vfh_half_width
from ..planning._settings import (
    CASES,
    PLANNERS,
    REPLAN_MODES,
    PlannerSettings,
    planner_runs,
)
from ..planning._sharding import batch_mesh, plan_kernel_sharded, tgraph_kernel_sharded
from ..scene._scene import (
    _GRID_KEYS,
    SceneBatch,
    SceneDistribution,
    _grid_ints,
    _sample_grid,
    grid_to_metres,
    sample_scenes,
    scenes_from_grid,
)

__all__ = [
    "CARD_NAME",
    "COLUMNS",
    "DATA_DIR",
    "DATASET_FORMAT",
    "MANIFEST_NAME",
    "PARQUET_OPTIONS",
    "GenerateSummary",
    "dataset_card",
    "generate",
    "load",
    "load_table",
    "schema",
    "shard_name",
    "unpack_tgraph",
    "verify",
]

DATASET_FORMAT = "jaxretrieve.dataset/2"
OLD_FORMATS = ("jaxretrieve.dataset/1",)
"""Formats this version recognises and refuses (regenerate them)."""
MANIFEST_NAME = "manifest.json"
CARD_NAME = "README.md"
DATA_DIR = "data"
"""Sub-folder of DIR with the shards (and nothing else but hidden temporary files)."""
DEFAULT_BATCH_SIZE = 8192
"""Scenes per `plan_batch` call (the last batch of a shard is filled up with later scenes)."""
TGRAPH_CHUNK = 512
"""Scenes per step of the initial T-graph kernel, per device (bounds its memory)."""
_MAX_DEVICES = 4096

PARQUET_OPTIONS: dict[str, Any] = dict(
    compression="zstd",
    compression_level=3,
    use_dictionary=True,
    write_statistics=True,
    version="2.6",
    data_page_version="1.0",
    data_page_size=1 << 20,
    row_group_size=16384,
    store_schema=True,
    write_page_index=False,
    write_page_checksum=False,
    use_byte_stream_split=False,
)
"""Fixed `pyarrow.parquet.write_table` options: part of the byte-identity contract."""

_SHARD_RE = re.compile(r"^n(\d+)-shard(\d{5,})\.parquet$")
_TMP_RE = re.compile(r"^\.(n\d+-shard\d{5,}\.parquet|manifest\.json|README\.md)\..*\.tmp$")

# (name, arrow type, description with units). Per-run columns follow, see `_run_columns`.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("seed", "int64", "scene seed of `sample_scenes`"),
    (
        "index",
        "int64",
        "global scene index k of the seed: the scene is "
        "sample_scenes(seed, 1, n_objects, start_index=k)",
    ),
    ("n_objects", "int16", "N, objects in the scene, target included"),
    ("shelf_size", "list<float32>", "(3,) shelf interior W, D, H, metres"),
    ("robot_xy", "list<float32>", "(2,) hand home point p_R, metres, shelf frame"),
    ("camera_xyz", "list<float32>", "(3,) camera position, metres, shelf frame"),
    ("xy", "list<float32>", "(2N,) object centres x0, y0, x1, y1, ..., metres, shelf frame"),
    ("radius", "list<float32>", "(N,) object radii, metres"),
    ("height", "list<float32>", "(N,) object heights, metres (bottoms on the floor z = 0)"),
    ("target", "int16", "target object index in [0, N)"),
    (
        "tgraph_bits",
        "binary",
        "T-graph of the initial scene: np.packbits of the strict upper "
        "triangle, row-major, of the (N+1)x(N+1) adjacency (node N = robot), MSB first, "
        "ceil(N(N+1)/16) bytes; see unpack_tgraph",
    ),
    ("n_edges", "int16", "edges of that T-graph (robot edges included)"),
    ("accessible", "list<int16>", "objects adjacent to the robot node of that T-graph, ascending"),
)


def _run_columns(planner: str, case: str, motion: str = "none") -> tuple[tuple[str, str, str], ...]:
    p = f"{planner}_{case}"
    level = "task level (motion always feasible)" if motion == "none" else f"motion {motion}"
    what = f"planner {planner!r}, Case {case}, {level}"
    return (
        (
            f"{p}_relocations",
            "list<int16>",
            f"objects picked in order, target last on success; {what}",
        ),
        (f"{p}_success", "bool", f"the target was picked; {what}"),
        (
            f"{p}_n_relocated",
            "int16",
            f"#relocated = length of {p}_relocations (target included); {what}",
        ),
        (
            f"{p}_initial_plan",
            "list<int16>",
            f"the first plan (RelocPath of the first T-graph "
            f"for 'proposed', the first removal list for baselines; empty if none); {what}",
        ),
        (f"{p}_n_revealed", "int16", f"objects that became known during the run; {what}"),
        (f"{p}_n_replans", "int16", f"plans computed after the first; {what}"),
        (
            f"{p}_step_searched",
            "list<bool>",
            f"per pick k (aligned with {p}_relocations): chosen by the Volume search of "
            f"Alg. 4 (target not yet seen); {what}",
        ),
        (
            f"{p}_step_replanned",
            "list<bool>",
            f"per pick k: the plan was recomputed after pick k (a 'replanned' event); {what}",
        ),
        (
            f"{p}_revealed_at",
            "list<int16>",
            f"(N,) per object: the pick k after which it became known (a 'revealed' event), "
            f"-1 if known from the start or never seen; {what}",
        ),
    )


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - pyarrow is a dependency of the dataset layer
        raise ImportError("jaxretrieve datasets need pyarrow: pip install pyarrow") from None
    return pa, pq


def _arrow_type(spec: str):
    pa, _ = _pa()
    simple = {
        "int64": pa.int64(),
        "int16": pa.int16(),
        "bool": pa.bool_(),
        "binary": pa.binary(),
        "float32": pa.float32(),
    }
    if spec.startswith("list<"):
        return pa.list_(simple[spec[5:-1]])
    return simple[spec]


def schema(runs: Sequence[tuple[str, str]] = (("proposed", "I"),), motion: str = "none"):
    """The `pyarrow.Schema` of a dataset with these (planner, case) runs (field metadata holds
    each column's description); with motion "ompl" every run also has the columns of
    `_dataset_motion.motion_columns` (events, failure reason, caps, trajectories)."""
    pa, _ = _pa()
    cols = [(n, _arrow_type(t), d) for n, t, d in COLUMNS]
    for p, k in runs:
        cols += [(n, _arrow_type(t), d) for n, t, d in _run_columns(p, k, motion)]
        if motion != "none":
            from ._dataset_motion import motion_columns

            cols += motion_columns(p, k)
    return pa.schema([pa.field(n, t, metadata={"description": d}) for n, t, d in cols])


def shard_name(n_objects: int, shard: int) -> str:
    """File name of shard k of N: `n{N}-shard{k:05d}.parquet`."""
    return f"n{int(n_objects)}-shard{int(shard):05d}.parquet"


def unpack_tgraph(bits: bytes | np.ndarray, n_objects: int) -> np.ndarray:
    """(N+1, N+1) bool adjacency (node N = robot) from a `tgraph_bits` value."""
    n1 = int(n_objects) + 1
    iu = np.triu_indices(n1, 1)
    flat = np.unpackbits(np.frombuffer(bytes(bits), np.uint8))[: iu[0].size].astype(bool)
    if flat.size != iu[0].size:
        raise ValueError(f"tgraph_bits: {len(bytes(bits))} bytes is too short for N={n_objects}")
    adj = np.zeros((n1, n1), bool)
    adj[iu] = flat
    return adj | adj.T


# ----------------------------------------------------------------------------------------------
# Parameters and manifest
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Shard:
    n_objects: int
    shard: int
    start: int
    rows: int

    @property
    def file(self) -> str:
        """Path relative to DIR: `data/n{N}-shard{k:05d}.parquet`."""
        return f"{DATA_DIR}/{shard_name(self.n_objects, self.shard)}"


def _shards(n_objects: Sequence[int], count: int, shard_size: int) -> list[_Shard]:
    out = []
    for n in n_objects:
        for k in range(math.ceil(count / shard_size)):
            start = k * shard_size
            out.append(_Shard(int(n), k, start, min(shard_size, count - start)))
    return out


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj))


def _runs(planners: Sequence[str], cases: Sequence[str]) -> list[tuple[str, str]]:
    return planner_runs(planners, cases)


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _check_choices(name: str, values: Any, allowed: Sequence[str]) -> list[str]:
    if isinstance(values, str):
        values = [values]
    values = list(values)
    if not values:
        raise ValueError(f"{name}: expected at least one of {tuple(allowed)}")
    for v in values:
        if v not in allowed:
            raise ValueError(f"{name}: expected values in {tuple(allowed)}, got {v!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"{name}: repeated value in {values}")
    return values


def _parameters(
    n_objects,
    count,
    cases,
    planners,
    seed,
    shard_size,
    replan,
    motion,
    settings: PlannerSettings,
    distribution: SceneDistribution,
) -> dict[str, Any]:
    s = settings.to_json()
    for k in ("planner", "case", "replan"):
        s.pop(k)
    return _jsonable(
        {
            "n_objects": list(n_objects),
            "count": count,
            "cases": list(cases),
            "planners": list(planners),
            "runs": [list(r) for r in _runs(planners, cases)],
            "seed": seed,
            "shard_size": shard_size,
            "replan": replan,
            "motion": motion,
            "planner_settings": s,
            "scene_distribution": dataclasses.asdict(distribution),
        }
    )


def _diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in list(old) + [k for k in new if k not in old]:
            key = f"{prefix}.{k}" if prefix else k
            if k not in old:
                out.append(f"{key} (missing) != {new[k]!r}")
            elif k not in new:
                out.append(f"{key} {old[k]!r} != (missing)")
            else:
                out += _diff(old[k], new[k], key)
        return out
    return [] if old == new else [f"{prefix} {old!r} != {new!r}"]


def _version() -> str:
    from .._version import __version__

    return __version__


def _manifest(
    params: dict, shards_done: dict[str, dict], plan: list[_Shard], complete: bool
) -> dict[str, Any]:
    pa, _ = _pa()
    runs = [tuple(r) for r in params["runs"]]
    sch = schema(runs, params.get("motion", "none"))
    return {
        "format": DATASET_FORMAT,
        "jaxretrieve_version": _version(),
        "software": {"pyarrow": pa.__version__, "jax": jax.__version__, "numpy": np.__version__},
        "parameters": params,
        "layout": {
            "file_pattern": DATA_DIR + "/n{N}-shard{k:05d}.parquet",
            "card": CARD_NAME,
            "shard": "scenes [k * shard_size, (k + 1) * shard_size) of the seed with N objects",
            "tgraph_bits": COLUMNS[10][2],
            "parquet_options": PARQUET_OPTIONS,
        },
        "schema": {
            f.name: {"type": str(f.type), "description": f.metadata[b"description"].decode()}
            for f in sch
        },
        "n_shards": len(plan),
        "n_rows": sum(s.rows for s in plan),
        "complete": complete,
        "shards": [shards_done[s.file] for s in plan if s.file in shards_done],
    }


def _write_text(path: Path, text: str, what: str) -> None:
    """Atomic text write; an OSError names the file and says the finished shards are intact."""
    try:
        atomic_write(path, [text])
    except OSError as exc:
        err = OSError(
            f"{path}: writing {what} failed ({exc.strerror or exc}); finished shards are "
            "intact, rerun to resume"
        )
        err.errno = exc.errno
        raise err from exc


def _write_manifest(out_dir: Path, manifest: dict) -> None:
    _write_text(out_dir / MANIFEST_NAME, json.dumps(manifest, indent=1) + "\n", "the manifest")


def _read_manifest(out_dir: Path) -> dict[str, Any]:
    path = out_dir / MANIFEST_NAME
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{out_dir}: no {MANIFEST_NAME} (not a jaxretrieve dataset)") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    try:
        man = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"{path}: invalid JSON ({exc})") from None
    if isinstance(man, dict) and man.get("format") in OLD_FORMATS:
        raise ValueError(
            f"{path}: dataset format {man['format']!r} (shards beside manifest.json) is not "
            f"supported by this version ({DATASET_FORMAT!r}: shards under {DATA_DIR}/, a "
            f"{CARD_NAME} card); regenerate it into a new folder"
        )
    if not isinstance(man, dict) or man.get("format") != DATASET_FORMAT:
        got = man.get("format") if isinstance(man, dict) else type(man).__name__
        raise ValueError(f"{path}: format: expected {DATASET_FORMAT!r}, got {got!r}")
    for key, kind in (("parameters", dict), ("shards", list)):
        if not isinstance(man.get(key), kind):
            raise ValueError(f"{path}: {key!r}: expected a JSON {kind.__name__}")
    try:
        p = man["parameters"]
        _shards(p["n_objects"], int(p["count"]), int(p["shard_size"]))
        for s in man["shards"]:
            str(s["file"]), int(s["rows"]), str(s["sha256"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: malformed manifest ({type(exc).__name__}: {exc})") from None
    return man


def dataset_card(parameters: dict[str, Any]) -> str:
    """The dataset card `DIR/README.md` of a dataset with these manifest parameters.

    A YAML header in the Hugging Face convention (`configs:` with `data_files:`, so that
    `datasets.load_dataset(DIR)` finds the shards: config "default" = every shard, plus one
    config "n{N}" per N when there are several), then a short description of the files, the
    readers and the columns. A function of the parameters and the package version only.
    """
    p = parameters
    ns = [int(n) for n in p["n_objects"]]
    runs = [tuple(r) for r in p["runs"]]
    configs = [("default", f"{DATA_DIR}/*.parquet")]
    if len(ns) > 1:
        configs += [(f"n{n}", f"{DATA_DIR}/n{n}-shard*.parquet") for n in ns]
    head = ["---", "pretty_name: jaxretrieve target retrieval problems", "tags:"]
    head += ["- robotics", "- task-planning", "- parquet", "configs:"]
    for name, glob in configs:
        head += [
            f"- config_name: {name}",
            "  data_files:",
            "  - split: train",
            f'    path: "{glob}"',
        ]
    head.append("---")

    def words(values) -> str:
        return ", ".join(str(v) for v in values)

    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    sched = ", ".join(f"{a} Case {b}" for a, b in runs)
    body = [
        "",
        "# Target retrieval problems (jaxretrieve dataset)",
        "",
        "Retrieval problems in a cluttered shelf (Nam et al., ICRA 2020): one row per scene with",
        "the scene, its initial T-graph, the objects accessible from the robot, and the plan of",
        "every planner and perception case: "
        + (
            "task level (motion always feasible)."
            if p.get("motion", "none") == "none"
            else "with motion planning (OMPL RRTConnect, JACO2-class arm), trajectories included."
        ),
        "",
        f"Made by jaxretrieve {_version()} (format `{DATASET_FORMAT}`):",
        "",
        f"- N = {words(ns)} objects (target included), {p['count']} scenes per N, seed "
        f"{p['seed']}, shards of {p['shard_size']} scenes;",
        f"- runs: {sched}; replanning `{p['replan']}`, motion `{p['motion']}`;",
        "- every parameter, the software versions and each shard's row count and sha256 are in",
        "  `manifest.json`; `jaxretrieve dataset verify DIR` re-checks the files.",
        "",
        "## Files",
        "",
        f"- `{DATA_DIR}/n{{N}}-shard{{k:05d}}.parquet`: scenes k * shard_size ... "
        "(k + 1) * shard_size - 1 of the",
        "  seed with N objects, in index order (only shards live in this folder).",
        "- `manifest.json`: format, parameters, versions, schema, shards (path, rows, sha256).",
        "- `README.md`: this card.",
        "",
        "## Reading (no custom code)",
        "",
        "```python",
        'pyarrow.dataset.dataset("DIR/data").to_table()   # or pyarrow.parquet.read_table',
        'pandas.read_parquet("DIR/data")',
        'polars.read_parquet("DIR/data/*.parquet")',
        'datasets.load_dataset("DIR", split="train")'
        + ('   # name="n12" etc.: one N' if len(ns) > 1 else ""),
        'jaxretrieve.dataset.load("DIR")                  # a SceneBatch, checksums verified',
        "```",
        "",
        "Rows are in index order within a file; readers of the folder take the files in name",
        "order. `(n_objects, index)` identifies a row; scene `index` of the seed is",
        "`jaxretrieve.sample_scenes(seed, 1, N, start_index=index)`.",
        "",
        "## Conventions",
        "",
        "Lengths in metres in the shelf frame: origin at the front-left corner of the shelf",
        "floor, x to the right, y into the shelf, z up; the front (y = 0) is open. Objects are",
        "upright cylinders standing on the floor. Object indices are the slots 0 ... N-1 of the",
        "scene; in the T-graph the robot node is N. List columns of per-object values hold",
        "exactly N values (x and y interleaved for `xy`).",
        "",
        "## Columns",
        "",
        "| column | type | description |",
        "| --- | --- | --- |",
    ]
    for f in schema(runs, p.get("motion", "none")):
        desc = f.metadata[b"description"].decode()
        body.append(f"| `{f.name}` | {f.type} | {cell(desc)} |")
    return "\n".join(head + body) + "\n"


def _write_card(out_dir: Path, params: dict[str, Any]) -> None:
    _write_text(out_dir / CARD_NAME, dataset_card(params), "the dataset card")


def _sha256_file(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 22), b""):
                h.update(block)
    except FileNotFoundError:
        return None
    return h.hexdigest()


# ----------------------------------------------------------------------------------------------
# One shard: sample, T-graph, plan, to Arrow, to Parquet bytes
# ----------------------------------------------------------------------------------------------


def _list_array(values: np.ndarray, lengths: np.ndarray):
    pa, _ = _pa()
    offsets = np.zeros(lengths.size + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values))


def _fixed_lists(arr: np.ndarray):
    """(B, K...) array -> list column of the K... values of each row, flattened."""
    b = arr.shape[0]
    flat = np.ascontiguousarray(arr.reshape(b, -1))
    return _list_array(flat.reshape(-1), np.full(b, flat.shape[1], np.int32))


def _ragged(padded: np.ndarray, lengths: np.ndarray, dtype=np.int16):
    """(B, M) padded rows and (B,) lengths -> list<dtype> of the first lengths[i] values."""
    keep = np.arange(padded.shape[1])[None, :] < lengths[:, None]
    return _list_array(padded[keep].astype(dtype), lengths.astype(np.int32))


def _sample_chunk(
    seed: int, chunk: int, n: int, start: int, take: int, dist: SceneDistribution
) -> SceneBatch:
    """`chunk` scenes from `start` (one compiled shape); rows past `take` only fill the batch."""
    try:
        return sample_scenes(seed, chunk, n, start_index=start, distribution=dist)
    except ValueError:
        if take == chunk:
            raise
    # A filler scene failed to sample: sample the real rows alone (raises if one of them
    # fails), and fill up with copies of the last one.
    real = sample_scenes(seed, take, n, start_index=start, distribution=dist)
    fill = jnp.full((chunk - take,), take - 1)
    return jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a[fill]]), real)


def _local_devices(count: int | None) -> list:
    """The first `count` (None: all) of this process's `jax.local_devices()`."""
    devs = jax.local_devices()
    if count is None:
        return devs
    if count > len(devs):
        raise ValueError(
            f"devices: {count} requested, this process has {len(devs)} {devs[0].platform} device(s)"
        )
    return devs[:count]


@partial(jax.jit, static_argnames=("chunk", "n", "dist", "mesh"))
def _sample_sharded(key, start, chunk: int, n: int, dist: SceneDistribution, mesh):
    """Scenes start ... start + chunk - 1 of the seed `key`, each device sampling its block of
    the mesh's batch axis; (SceneBatch, ok (chunk,)) with no host check of ok (the caller's)."""
    per = chunk // mesh.size
    grid = _grid_ints(dist)
    grid_arr = jnp.asarray([grid[k] for k in _GRID_KEYS], jnp.int32)

    def block(key, start):
        first = start + jax.lax.axis_index(_sharding.AXIS).astype(jnp.int32) * per
        idx = first + jnp.arange(per, dtype=jnp.int32)
        x, y, r, h, valid, target, ok = _sample_grid(
            key, idx, grid_arr, n, n, int(dist.candidates), int(dist.max_rounds)
        )
        return scenes_from_grid(x, y, r, h, valid, target, dist), ok

    return jax.shard_map(
        block,
        mesh=mesh,
        in_specs=(PartitionSpec(), PartitionSpec()),
        out_specs=PartitionSpec(_sharding.AXIS),
        check_vma=False,
    )(key, start)


def _batch_kernels(job, n: int, start: int, take: int, chunk: int, tg_graph, tg_plan, mesh):
    """Sampling, initial T-graphs and every run's plans of one batch, on the device(s).

    `mesh` None: the one-device kernels (`sample_scenes`, `tgraph_kernel`, `plan_batch`);
    else the sharded ones, dispatched one after the other with no host round trip (the
    sampling failures are checked on the host after the kernels). Returns device arrays.
    """
    seed, dist = job["seed"], job["distribution"]
    runs = job["runs"] if job.get("motion", "none") == "none" else []  # motion: per scene
    if mesh is None:
        scenes = _sample_chunk(seed, chunk, n, start, take, dist)
        adj = tgraph_kernel(scenes, tg_graph)
        results = [plan_batch(scenes, s, tg_plan) for _, s in runs]
        return scenes, adj, results
    scenes, ok = _sample_sharded(jax.random.key(seed), jnp.int32(start), chunk, n, dist, mesh)
    adj = tgraph_kernel_sharded(scenes, tg_graph, mesh)
    slots = default_slots(chunk // mesh.size)
    results = [
        plan_kernel_sharded(scenes, s, tg_plan, vfh_half_width(s.vfh_range_deg), slots, mesh)
        for _, s in runs
    ]
    if not np.asarray(ok)[:take].all():
        # A real row could not be sampled: sample_scenes raises its message. (Rows past
        # `take` only fill the batch; their results are dropped.)
        sample_scenes(seed, take, n, start_index=start, distribution=dist)
        raise AssertionError("sampling failed in the sharded sampler only")  # pragma: no cover
    return scenes, adj, results


def _compute_shard(
    job: dict[str, Any], shard: _Shard, on_batch: Callable[[int], None] | None = None
) -> tuple[bytes, dict]:
    """Parquet bytes of one shard and its timings (kernel_s, host_s, serialize_s)."""
    pa, pq = _pa()
    seed, n = job["seed"], shard.n_objects
    dist: SceneDistribution = job["distribution"]
    runs: list[tuple[tuple[str, str], PlannerSettings]] = job["runs"]
    mesh = None
    chunk = job["chunk"]
    if job.get("kernel_path", "mesh") == "mesh":
        mesh = batch_mesh(_local_devices(job.get("devices")))
        chunk = -(-chunk // mesh.size) * mesh.size  # a multiple of the device count
    # Static T-graph bounds valid for every scene of the distribution (radii >= the smallest
    # grid radius): one compiled kernel for every batch, results independent of the batch.
    grid = _grid_ints(dist)
    r_min = float(grid_to_metres(np.array([grid["r_lo"]], np.int32), dist.quantum_um)[0])
    tg_plan = resolve_tgraph_settings(
        runs[0][1].tgraph, subsets=True, radius_min=r_min, shelf_max=dist.shelf_size
    )
    tg_graph = dataclasses.replace(tg_plan, chunk=TGRAPH_CHUNK)
    iu = np.triu_indices(n + 1, 1)
    kernel_s = host_s = 0.0
    parts: dict[str, list] = {}

    def add(name, arrow_array):
        parts.setdefault(name, []).append(arrow_array)

    end = shard.start + shard.rows
    for start in range(shard.start, end, chunk):
        take = min(chunk, end - start)
        t0 = time.perf_counter()
        scenes, adj, results = _batch_kernels(job, n, start, take, chunk, tg_graph, tg_plan, mesh)
        jax.block_until_ready((scenes, adj, results))
        t1 = time.perf_counter()
        sc = {k: v[:take] for k, v in scenes.to_numpy().items()}
        bits = np.asarray(adj)[:take][:, iu[0], iu[1]]
        add("seed", pa.array(np.full(take, seed, np.int64)))
        add("index", pa.array(np.arange(start, start + take, dtype=np.int64)))
        add("n_objects", pa.array(np.full(take, n, np.int16)))
        for name in ("shelf_size", "robot_xy", "camera_xyz", "xy", "radius", "height"):
            add(
                name,
                _fixed_lists(sc[name][:, :n] if name in ("xy", "radius", "height") else sc[name]),
            )
        add("target", pa.array(sc["target"].astype(np.int16)))
        packed = np.ascontiguousarray(np.packbits(bits, axis=1))
        offsets = np.arange(take + 1, dtype=np.int32) * packed.shape[1]
        add(
            "tgraph_bits",
            pa.Array.from_buffers(
                pa.binary(), take, [None, pa.py_buffer(offsets), pa.py_buffer(packed)]
            ),
        )
        add("n_edges", pa.array(bits.sum(axis=1).astype(np.int16)))
        acc = np.asarray(adj)[:take, n, :n]
        order = np.where(acc, np.arange(n)[None, :], n)
        add("accessible", _ragged(np.sort(order, axis=1), acc.sum(axis=1)))
        if job.get("motion", "none") != "none":
            from ._dataset_motion import motion_run_arrays, plan_with_motion_rows

            t_m = time.perf_counter()
            planned = plan_with_motion_rows(scenes, start, take, seed, n, runs)
            for ((planner, case), _), rows in zip(runs, planned, strict=True):
                for name, arr in motion_run_arrays(planner, case, rows, n).items():
                    add(name, arr)
            t_motion = time.perf_counter() - t_m
            kernel_s += t_motion  # motion planning counts as planning, not host conversion
            t1 += t_motion
        else:
            for ((planner, case), _), res in zip(runs, results, strict=True):
                p = f"{planner}_{case}"
                r = {k: np.asarray(v)[:take] for k, v in dataclasses.asdict(res).items()}
                add(f"{p}_relocations", _ragged(r["executed"], r["n_executed"]))
                add(f"{p}_success", pa.array(r["success"].astype(bool)))
                add(f"{p}_n_relocated", pa.array(r["n_executed"].astype(np.int16)))
                add(f"{p}_initial_plan", _ragged(r["initial_plan"], r["n_initial"]))
                add(f"{p}_n_revealed", pa.array(r["n_revealed"].astype(np.int16)))
                add(f"{p}_n_replans", pa.array(r["n_replans"].astype(np.int16)))
                flags = r["step_flags"]
                add(f"{p}_step_searched", _ragged((flags & SEARCHED) != 0, r["n_executed"], bool))
                add(f"{p}_step_replanned", _ragged((flags & REPLANNED) != 0, r["n_executed"], bool))
                add(f"{p}_revealed_at", _fixed_lists(r["revealed_at"][:, :n].astype(np.int16)))
        kernel_s += t1 - t0
        host_s += time.perf_counter() - t1
        if on_batch is not None:
            on_batch(take)
    t2 = time.perf_counter()
    sch = schema([r for r, _ in runs], job.get("motion", "none")).with_metadata(
        {
            "jaxretrieve": json.dumps(
                {
                    "format": DATASET_FORMAT,
                    "seed": seed,
                    "n_objects": n,
                    "shard": shard.shard,
                    "start_index": shard.start,
                    "rows": shard.rows,
                }
            )
        }
    )
    # One contiguous chunk per column: the file's layout depends on the rows only.
    table = pa.Table.from_arrays([pa.concat_arrays(parts[f.name]) for f in sch], schema=sch)
    t3 = time.perf_counter()
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **PARQUET_OPTIONS)
    data = sink.getvalue().to_pybytes()
    host_s += t3 - t2
    return data, {"kernel_s": kernel_s, "host_s": host_s, "serialize_s": time.perf_counter() - t3}


def _worker_init() -> None:
    # Several processes on one accelerator must not each preallocate most of its memory.
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")


def _compute_shard_task(job: dict[str, Any], shard: _Shard) -> tuple[bytes, dict]:
    _worker_init()
    return _compute_shard(job, shard)


def _write_shard(out_dir: Path, name: str, data: bytes) -> None:
    """`name` (relative to DIR) via a hidden temp file in its folder, fsync, rename, fsync the
    folder; the temp file is removed on failure."""
    atomic_write(out_dir / name, [data], fsync_folder=True)


# ----------------------------------------------------------------------------------------------
# Progress and summary
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class GenerateSummary:
    """What a `generate` call did.

    Attributes:
        out_dir: the dataset folder.
        instances: rows computed and written by this call.
        instances_skipped: rows of shards that were already complete (resume).
        shards_written, shards_skipped: shard counts.
        wall_s: wall time of the call.
        kernel_s: sampling + T-graph + planning kernels (device time, summed over workers).
        host_s: device -> host copies and building the Arrow columns.
        write_s: Parquet encoding plus writing, fsync and rename of the files.
    """

    out_dir: str
    instances: int = 0
    instances_skipped: int = 0
    shards_written: int = 0
    shards_skipped: int = 0
    wall_s: float = 0.0
    kernel_s: float = 0.0
    host_s: float = 0.0
    write_s: float = 0.0

    @property
    def instances_per_s(self) -> float:
        return self.instances / self.wall_s if self.wall_s > 0 else float("nan")

    def __str__(self) -> str:
        busy = self.kernel_s + self.host_s + self.write_s
        split = ", ".join(
            f"{name} {t:.1f} s ({100 * t / busy:.0f}%)" if busy > 0 else f"{name} {t:.1f} s"
            for name, t in (
                ("kernels/planning", self.kernel_s),
                ("host conversion", self.host_s),
                ("parquet writing", self.write_s),
            )
        )
        skipped = (
            f"; {self.shards_skipped} complete shard(s) ({self.instances_skipped} "
            "instances) skipped"
            if self.shards_skipped
            else ""
        )
        return (
            f"generated {self.instances} instances in {self.shards_written} shard(s) in "
            f"{self.wall_s:.1f} s: {self.instances_per_s:.0f} instances/s ({split}){skipped}"
            f" -> {self.out_dir}"
        )


def _Progress(enabled: bool, total: int, done: int) -> Progress:
    """The progress bar of `generate` (instances, instances/s, ETA), or nothing."""
    return Progress("generate", total, done, rate="inst", enabled=enabled)


# ----------------------------------------------------------------------------------------------
# generate
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GenerateSpec:
    """What a dataset holds (the parameters its manifest records; `generate` validates them).

    Attributes:
        n_objects: object counts N (target included), one set of shards each.
        count: scenes per N.
        cases: perception cases, from "I", "II", "III".
        planners: from "proposed", "distance", "vfh".
        seed: scene seed in [0, 2**32).
        shard_size: scenes per shard.
        replan: "always" or "on_change" (the proposed planner; `PlannerSettings.replan`).
        motion: "none" (task level, `plan_batch`) or "ompl" (per scene with OMPL RRTConnect).
        settings: base `PlannerSettings` (T-graph, perception, ...); its planner, case and
            replan fields are replaced per run. None: the defaults.
        distribution: the `SceneDistribution`; None: the paper's.
    """

    n_objects: Sequence[int] = (20,)
    count: int = 1000
    cases: Sequence[str] = CASES
    planners: Sequence[str] = ("proposed",)
    seed: int = 0
    shard_size: int = 100000
    replan: str = "always"
    motion: str = "none"
    settings: PlannerSettings | None = None
    distribution: SceneDistribution | None = None


def generate(
    out_dir: str | os.PathLike,
    spec: GenerateSpec | None = None,
    *,
    backend: str = "local",
    workers: int = 1,
    progress: bool = True,
    batch_size: int = DEFAULT_BATCH_SIZE,
    devices: int | None = None,
    **fields: Any,
) -> GenerateSummary:
    """Generates (or resumes) a dataset of retrieval problems with T-graphs and task-level plans.

    `count` scenes per N of the seed, in shards of `shard_size` scenes (module docstring gives the
    layout and schema); every (planner, case) pair is planned at task level with `plan_batch`,
    except the baselines in Case III (they need the target's pose: paper, Sec. V-A). Rerunning
    the same call resumes: complete shards (sha256 as in the manifest) are skipped.

    What the dataset holds is a `GenerateSpec`: pass one as `spec`, or its fields as keywords
    (`generate(out, n_objects=(12,), count=300, cases=("I",))`), or both (keywords replace the
    spec's fields). The other arguments say how it is computed and do not change the files.

    Args:
        out_dir: dataset folder (created if needed).
        spec: a `GenerateSpec` (default: `GenerateSpec()`).
        n_objects: object counts N (target included), one set of shards each.
        count: scenes per N.
        cases: perception cases, from "I", "II", "III".
        planners: from "proposed", "distance", "vfh".
        seed: scene seed in [0, 2**32).
        shard_size: scenes per shard.
        backend: "local" (this machine; `workers` processes) or "ray" (one Ray task per shard;
            connects to the cluster of RAY_ADDRESS if set, else starts a local Ray with
            `workers` CPUs). Ray workers send the shard bytes back; only this process writes.
        workers: shards computed at once (1: in this process, sharing its compiled kernels).
        replan: "always" or "on_change" (the proposed planner; `PlannerSettings.replan`).
        progress: show a progress bar (only on a terminal) and print a summary to stderr.
        motion: "none" (task level, `plan_batch`) or "ompl": every run planned per scene with
            OMPL RRTConnect motion planning (`jaxretrieve.motion`, needs mujoco, ompl and
            mink; about a second per scene and run on one core: use `workers`), with the
            event log, failure reason, safety caps and joint trajectories per run
            (`_dataset_motion`).
        batch_size: scenes per batch of the kernels (over all devices; rounded up to a
            multiple of the device count); does not change the files.
        devices: how many of the local devices (`jax.local_devices()`, in order) each
            process computing shards spreads its batches over; None: all of them. Does not
            change the files. On a multi-GPU host use `workers=1` and let this take the GPUs.
        settings: base `PlannerSettings` (edge rule, robot size, perception, ...); its planner,
            case and replan fields are replaced.
        distribution: the `SceneDistribution` (default: the paper's).

    Returns:
        A `GenerateSummary`.

    Raises:
        ValueError: bad arguments, or `out_dir` holds a dataset made with other parameters.
        OSError: a shard or the manifest could not be written (the message names it); the
            shards finished before stay valid and a rerun resumes.
        ImportError: backend "ray" without ray installed.
    """
    t_start = time.perf_counter()
    if spec is None:
        spec = GenerateSpec()
    if not isinstance(spec, GenerateSpec):
        raise ValueError(f"spec: expected a GenerateSpec, got {type(spec).__name__}")
    unknown = sorted(set(fields) - {f.name for f in dataclasses.fields(GenerateSpec)})
    if unknown:
        raise TypeError(f"generate() got unexpected keyword argument(s) {', '.join(unknown)}")
    spec = dataclasses.replace(spec, **fields)
    n_objects, count, cases, planners = spec.n_objects, spec.count, spec.cases, spec.planners
    seed, shard_size, replan, motion = spec.seed, spec.shard_size, spec.replan, spec.motion
    settings, distribution = spec.settings, spec.distribution
    if motion not in ("none", "ompl"):
        raise ValueError(f"motion: expected 'none' or 'ompl', got {motion!r}")
    if motion == "ompl":
        try:
            import jaxretrieve.motion  # noqa: F401  (fail before touching the folder)
        except ImportError as exc:
            raise ImportError(f"motion 'ompl' needs mujoco, ompl and mink: {exc}") from None
    if isinstance(n_objects, (int, np.integer)):
        n_objects = [n_objects]
    n_objects = list(n_objects)
    if not n_objects or not all(_is_int(n) and n >= 1 for n in n_objects):
        raise ValueError(f"n_objects: expected positive integers, got {n_objects!r}")
    if len(set(n_objects)) != len(n_objects):
        raise ValueError(f"n_objects: repeated value in {n_objects}")
    n_objects = [int(n) for n in n_objects]
    for name, v in (
        ("count", count),
        ("shard_size", shard_size),
        ("workers", workers),
        ("batch_size", batch_size),
    ):
        if not _is_int(v) or v < 1:
            raise ValueError(f"{name}: expected a positive integer, got {v!r}")
    if not _is_int(seed) or not 0 <= seed < 2**32:
        raise ValueError(f"seed: expected an integer in [0, 2**32), got {seed!r}")
    if devices is not None and (not _is_int(devices) or devices < 1):
        raise ValueError(f"devices: expected a positive integer or None, got {devices!r}")
    # Room for the batch padding: the rounding up to the device count included.
    max_count = 2**31 - batch_size - _MAX_DEVICES
    if count > max_count:
        raise ValueError(f"count: at most {max_count} scenes per N, got {count}")
    cases = _check_choices("cases", cases, CASES)
    planners = _check_choices("planners", planners, PLANNERS)
    if replan not in REPLAN_MODES:
        raise ValueError(f"replan: expected one of {REPLAN_MODES}, got {replan!r}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend: expected 'local' or 'ray', got {backend!r}")
    if backend == "ray":
        _import_ray()  # fail before touching the folder
    elif devices is not None and workers == 1:
        _local_devices(devices)  # this process computes the shards: fail before the folder
    runs = _runs(planners, cases)
    if not runs:
        raise ValueError(
            f"no (planner, case) to run: planners {planners} cannot run Case III "
            "(they need the target's pose)"
        )
    base = settings if settings is not None else PlannerSettings()
    if not isinstance(base, PlannerSettings):
        raise ValueError("settings: expected a PlannerSettings")
    dist = distribution if distribution is not None else SceneDistribution()
    if not isinstance(dist, SceneDistribution):
        raise ValueError("distribution: expected a SceneDistribution")
    run_settings = [
        ((p, c), dataclasses.replace(base, planner=p, case=c, replan=replan)) for p, c in runs
    ]
    params = _parameters(
        n_objects,
        int(count),
        cases,
        planners,
        int(seed),
        int(shard_size),
        replan,
        motion,
        base,
        dist,
    )

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    plan = _shards(n_objects, int(count), int(shard_size))
    done: dict[str, dict] = {}
    if (out / MANIFEST_NAME).exists():
        old = _read_manifest(out)
        diffs = []
        if old.get("jaxretrieve_version") != _version():
            diffs.append(
                f"jaxretrieve version {old.get('jaxretrieve_version')!r} != {_version()!r}"
            )
        diffs += _diff(old["parameters"], params)
        if diffs:
            raise ValueError(
                f"{out} was generated with different parameters (folder != this "
                f"run): {'; '.join(diffs)}; use a new folder"
            )
        listed = {s["file"]: s for s in old["shards"]}
        for s in plan:
            entry = listed.get(s.file)
            if (
                entry
                and entry.get("rows") == s.rows
                and _sha256_file(out / s.file) == entry["sha256"]
            ):
                done[s.file] = entry
    else:
        # Without a manifest the folder must hold nothing of a dataset (nor a card to overwrite).
        strays = sorted(
            p.name for p in out.iterdir() if _SHARD_RE.match(p.name) or p.name == CARD_NAME
        )
        data = out / DATA_DIR
        if data.is_dir():
            strays += sorted(
                f"{DATA_DIR}/{p.name}" for p in data.iterdir() if not p.name.startswith(".")
            )
        elif data.exists():
            strays.append(DATA_DIR)
        if strays:
            raise ValueError(
                f"{out}: holds {strays[0]}{', ...' if len(strays) > 1 else ''} but no "
                f"{MANIFEST_NAME}; use a new folder"
            )
    (out / DATA_DIR).mkdir(exist_ok=True)
    for folder in (out, out / DATA_DIR):  # temporary files of a killed run
        for p in folder.iterdir():
            if _TMP_RE.match(p.name):
                try:
                    p.unlink()
                except OSError:
                    pass

    summary = GenerateSummary(out_dir=str(out))
    summary.shards_skipped = len(done)
    summary.instances_skipped = sum(s.rows for s in plan if s.file in done)
    _write_manifest(out, _manifest(params, done, plan, complete=len(done) == len(plan)))
    _write_card(out, params)
    pending = [s for s in plan if s.file not in done]
    job = {
        "seed": int(seed),
        "distribution": dist,
        "runs": run_settings,
        "chunk": int(min(batch_size, shard_size, count)),
        "devices": devices,
        "kernel_path": "mesh",
        "motion": motion,
    }
    bar = _Progress(progress, sum(s.rows for s in plan), summary.instances_skipped)

    def finish(shard: _Shard, data: bytes, times: dict) -> None:
        t0 = time.perf_counter()
        try:
            _write_shard(out, shard.file, data)
        except OSError as exc:
            err = OSError(
                f"{out / shard.file}: writing shard failed ({exc.strerror or exc}); "
                f"{len(done)} finished shard(s) are intact, rerun to resume"
            )
            err.errno = exc.errno
            raise err from exc
        done[shard.file] = {
            "file": shard.file,
            "n_objects": shard.n_objects,
            "shard": shard.shard,
            "start_index": shard.start,
            "rows": shard.rows,
            "sha256": hashlib.sha256(data).hexdigest(),
        }
        _write_manifest(out, _manifest(params, done, plan, complete=len(done) == len(plan)))
        summary.shards_written += 1
        summary.instances += shard.rows
        summary.kernel_s += times["kernel_s"]
        summary.host_s += times["host_s"]
        summary.write_s += times["serialize_s"] + time.perf_counter() - t0

    try:
        if not pending:
            pass
        elif backend == "ray":
            _run_ray(job, pending, workers, finish, bar)
        elif workers == 1 or len(pending) == 1:
            for shard in pending:
                data, times = _compute_shard(job, shard, on_batch=bar.advance)
                finish(shard, data, times)
        else:
            _run_processes(job, pending, workers, finish, bar)
    finally:
        bar.close()
    # The manifest written after the last shard (or at the start, if none was left) is complete.
    summary.wall_s = time.perf_counter() - t_start
    if progress:
        print(f"jaxretrieve: {summary}", file=sys.stderr, flush=True)
    return summary


def _run_processes(job, pending: list[_Shard], workers: int, finish, bar: _Progress) -> None:
    import concurrent.futures as cf
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # JAX is not fork-safe
    with cf.ProcessPoolExecutor(
        max_workers=min(workers, len(pending)), mp_context=ctx, initializer=_worker_init
    ) as pool:
        futures = {pool.submit(_compute_shard, job, s): s for s in pending}
        try:
            for fut in cf.as_completed(futures):
                shard = futures[fut]
                data, times = fut.result()
                finish(shard, data, times)
                bar.advance(shard.rows)
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ImportError(
            "backend 'ray' needs ray: pip install 'jaxretrieve[dist]' (or pip install ray)"
        ) from None
    return ray


def _run_ray(job, pending: list[_Shard], workers: int, finish, bar: _Progress) -> None:
    ray = _import_ray()
    import warnings

    started = False
    if not ray.is_initialized():
        with warnings.catch_warnings():
            # Ray starts its processes with fork + exec; JAX's fork warning does not apply.
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            if os.environ.get("RAY_ADDRESS"):
                ray.init(logging_level="warning", log_to_driver=False)
            else:
                ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    logging_level="warning",
                    log_to_driver=False,
                )
        started = True
    running: dict[Any, _Shard] = {}
    try:
        task = ray.remote(num_cpus=1, max_retries=2)(_compute_shard_task)
        job_ref = ray.put(job)
        queue = list(pending)
        in_flight = 2 * workers  # bounds the shard bytes waiting in the object store
        while queue or running:
            while queue and len(running) < in_flight:
                s = queue.pop(0)
                running[task.remote(job_ref, s)] = s
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                shard = running.pop(ref)
                data, times = ray.get(ref)
                finish(shard, data, times)
                bar.advance(shard.rows)
    except BaseException:
        for ref in running:
            try:
                ray.cancel(ref)
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
        raise
    finally:
        if started:
            ray.shutdown()


# ----------------------------------------------------------------------------------------------
# verify and load
# ----------------------------------------------------------------------------------------------


def _open_dir(path: str | os.PathLike) -> tuple[Path, dict]:
    out = Path(path)
    if not out.exists():
        raise ValueError(f"{out}: no such folder")
    if not out.is_dir():
        raise ValueError(f"{out}: not a folder")
    return out, _read_manifest(out)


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
            rows = pq.ParquetFile(path_s).metadata.num_rows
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
