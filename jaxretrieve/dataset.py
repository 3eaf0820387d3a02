"""Datasets of retrieval problems as sharded Parquet: `generate`, `load`, `verify`.

    import jaxretrieve.dataset as ds
    ds.generate("out/", n_objects=(12, 16, 20), count=100_000, cases=("I", "II", "III"))
    scenes = ds.load("out/")           # a SceneBatch, every shard, in order
    problems = ds.verify("out/")       # [] when intact

    # No custom code needed to read it: the shards are out/data/*.parquet, and the dataset
    # card out/README.md declares them to `datasets.load_dataset("out/")`.
    pandas.read_parquet("out/data")

The layout, schema and determinism contract are described in `jaxretrieve._dataset`.
"""

from .datasets._dataset import CARD_NAME as CARD_NAME
from .datasets._dataset import COLUMNS as COLUMNS
from .datasets._dataset import DATA_DIR as DATA_DIR
from .datasets._dataset import DATASET_FORMAT as DATASET_FORMAT
from .datasets._dataset import MANIFEST_NAME as MANIFEST_NAME
from .datasets._dataset import PARQUET_OPTIONS as PARQUET_OPTIONS
from .datasets._dataset import GenerateSpec as GenerateSpec
from .datasets._dataset import GenerateSummary as GenerateSummary
from .datasets._dataset import dataset_card as dataset_card
from .datasets._dataset import generate as generate
from .datasets._dataset import load as load
from .datasets._dataset import load_table as load_table
from .datasets._dataset import schema as schema
from .datasets._dataset import shard_name as shard_name
from .datasets._dataset import unpack_tgraph as unpack_tgraph
from .datasets._dataset import verify as verify

__all__ = [
    "CARD_NAME",
    "COLUMNS",
    "DATA_DIR",
    "DATASET_FORMAT",
    "MANIFEST_NAME",
    "PARQUET_OPTIONS",
    "GenerateSpec",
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
