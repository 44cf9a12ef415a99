"""splatr_data: the dataset format — episode recordings (MCAP + Zarr), stage caches (Parquet),
manifests with provenance — and the typed records every other package shares.

Importing it never imports torch, MuJoCo, ai2thor or model code.
"""

__version__ = "0.1.0"

#: Version of the on-disk dataset format. Readers refuse files with a newer major version.
FORMAT_VERSION = "1.0"
