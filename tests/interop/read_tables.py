#!/usr/bin/env python3
"""Reads grasp tables with pyarrow and polars and prints a JSON summary on stdout.

Usage: read_tables.py FOLDER, where FOLDER holds the table folders `scenes/` and `grasps/`
(Parquet part files written by grasp-io). Used by tests/tests/interop_python.rs, which checks the
summary against what it wrote. Also opens `scenes` with Hugging Face `datasets`
(`load_dataset("parquet", ...)`, offline) and reports the features it sees: `rgb` and `mask` must
come out as `Image` features, decoded to PIL images, without a cast.
Needs: python3 -m pip install pyarrow polars numpy datasets pillow

Exit status 3 (and a message on stderr) when a module cannot be imported.
"""

import json
import os
import struct
import sys
import tempfile
from pathlib import Path

MISSING_MODULES = 3

try:
    import numpy as np
    import polars as pl
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import datasets
except ImportError as e:
    print(
        f"read_tables.py: {e} (python3 -m pip install pyarrow polars numpy datasets pillow)",
        file=sys.stderr,
    )
    sys.exit(MISSING_MODULES)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_info(data):
    """Size of a PNG from its IHDR chunk (no decoder needed)."""
    if data is None:
        return None
    data = bytes(data)
    if data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        return {"valid": False, "len": len(data)}
    width, height = struct.unpack(">II", data[16:24])
    bit_depth, colour_type = data[24], data[25]
    return {
        "valid": True,
        "len": len(data),
        "width": width,
        "height": height,
        "bit_depth": bit_depth,
        "colour_type": colour_type,
    }


def depth_info(data, width, height):
    """The depth bytes as the schema defines them: little-endian float32, row-major."""
    if data is None:
        return None
    depth = np.frombuffer(bytes(data), dtype="<f4").reshape(height, width)
    return {
        "shape": list(depth.shape),
        "first": float(depth[0, 0]),
        "last": float(depth[-1, -1]),
        "sum": float(depth.astype(np.float64).sum()),
        "zeros": int((depth == 0.0).sum()),
    }


def scene_summary(row):
    """Everything checked of one scenes row; `row` is a dict, from pyarrow or polars."""
    mask = row["mask"]
    return {
        "scene_id": row["scene_id"],
        "source": row["source"],
        "width_px": row["width_px"],
        "height_px": row["height_px"],
        "rgb_png": png_info(row["rgb"]["bytes"]),
        "rgb_path": row["rgb"]["path"],
        "mask_png": None if mask is None else png_info(mask["bytes"]),
        "depth": depth_info(row["depth_m"], row["width_px"], row["height_px"]),
        "depth_kind": row["depth_kind"],
        "fx": row["fx"],
        "cy": row["cy"],
        "world_from_camera": None if row["world_from_camera"] is None else list(row["world_from_camera"]),
        "sim_seed": None if row["sim"] is None else row["sim"]["seed"],
    }


def grasp_summary(row):
    trial = row["trial"]
    return {
        "scene_id": row["scene_id"],
        "grasp_index": row["grasp_index"],
        "x_px": row["x_px"],
        "theta_rad": row["theta_rad"],
        "success": row["success"],
        "score": row["score"],
        "trial_steps": None if trial is None else trial["steps"],
    }


def file_metadata(folder):
    """The grasp key-value metadata of every part file (they must agree)."""
    parts = sorted(p for p in folder.glob("*.parquet") if not p.name.startswith("."))
    values = set()
    for part in parts:
        kv = pq.ParquetFile(part).metadata.metadata or {}
        values.add(
            (
                kv.get(b"grasp.schema_version", b"").decode(),
                kv.get(b"grasp.table", b"").decode(),
            )
        )
    if len(values) != 1:
        raise SystemExit(f"{folder}: part files disagree on their metadata: {sorted(values)}")
    version, table = values.pop()
    return {"parts": len(parts), "schema_version": version, "table": table}


def read_table(folder, summarize):
    # pyarrow: as a dataset (hidden and _-prefixed files ignored) and as one table.
    dataset = ds.dataset(folder, format="parquet")
    table = pq.read_table(folder)
    assert table.num_rows == dataset.count_rows(), (table.num_rows, dataset.count_rows())
    # polars: the part files by glob.
    frame = pl.read_parquet(str(folder / "*.parquet"))
    return {
        **file_metadata(folder),
        "pyarrow": {
            "rows": table.num_rows,
            "columns": table.schema.names,
            "types": {f.name: str(f.type) for f in table.schema},
            "rows_summary": [summarize(r) for r in table.to_pylist()],
        },
        "polars": {
            "rows": frame.height,
            "columns": frame.columns,
            "types": {name: str(dtype) for name, dtype in frame.schema.items()},
            "rows_summary": [summarize(r) for r in frame.to_dicts()],
        },
    }


def hf_datasets(folder):
    """`scenes` through Hugging Face datasets: the feature type of every column, and the first
    row's images as decoded (mode and size)."""
    files = sorted(str(p) for p in folder.glob("*.parquet") if not p.name.startswith("."))
    with tempfile.TemporaryDirectory() as cache:
        d = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=cache)
        features = {name: type(f).__name__ for name, f in d.features.items()}
        first = d[0]

        def image(value):
            if value is None:
                return None
            return {"class": type(value).__name__, "mode": value.mode, "size": list(value.size)}

        return {
            "version": datasets.__version__,
            "rows": d.num_rows,
            "features": features,
            "first_rgb": image(first["rgb"]),
            "first_mask": image(first["mask"]),
        }


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    root = Path(argv[1])
    summary = {
        "versions": {"pyarrow": pa.__version__, "polars": pl.__version__, "numpy": np.__version__},
        "scenes": read_table(root / "scenes", scene_summary),
        "grasps": read_table(root / "grasps", grasp_summary),
        "datasets": hf_datasets(root / "scenes"),
    }
    json.dump(summary, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
