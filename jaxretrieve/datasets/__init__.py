"""Datasets (DESIGN.md "Files"): sharded Parquet of retrieval problems; the public namespace is
`jaxretrieve.dataset` (generate / load / verify)."""
