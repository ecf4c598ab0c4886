"""Recorded-frame outputs of the outcome model shipped with the package (issue 33).

The open loop needs the outcome model's probabilities on every recorded frame of its data set
(Methods 4.2: the human baseline, the cumulative entropy of the HSN prompt): about 443,000
windows for the default synthetic population, 40-100 s of CPU. The package ships them for the
default population and the shipped model, keyed by the data set's and the model's hashes
(``outcomes-<data hash[:16]>-<model hash[:16]>``), so a first run does not compute them.

Storage is exact: the float32 array (no float16), its four byte planes apart (the exponent
bytes of probabilities compress well, the low mantissa bytes do not), zlib-compressed (3.2 MB for the default population's 443,296
rows; read in about 0.1 s). A file is
used only when

* its key is the data set's and the model's (another data set or model computes its own),
* the sha256 of the decompressed float32 bytes is the manifest's, and
* a random sample of rows recomputed from scratch with the model agrees
  (:func:`verify_sample`; within :data:`SAMPLE_ATOL`: CPU kernels of another instruction set
  may round the last bit of a float32 otherwise).

Anything else falls back to computing every row.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from pathlib import Path

import numpy as np

from harness.paths import resources_dir

#: Where the shipped outputs live: ``<key>.f32.z`` and ``manifest.json``.
SHIPPED_DIR = resources_dir() / "openloop" / "recorded"
MANIFEST = "manifest.json"
#: Rows recomputed at load to check a shipped array against the model on this machine.
SAMPLE_ROWS = 64
#: Largest difference allowed between a shipped and a recomputed probability (a float32's
#: rounding across CPU instruction sets is about 1e-7 here).
SAMPLE_ATOL = 1e-5


def outcomes_key(data_hash: str, model_hash: str) -> str:
    """The cache and shipping key of a data set's recorded-frame outputs under a model."""
    return f"outcomes-{data_hash[:16]}-{model_hash[:16]}"


def _pack(probs: np.ndarray) -> bytes:
    a = np.ascontiguousarray(np.asarray(probs, "<f4").T)  # each class's series, then the next
    planes = a.view(np.uint8).reshape(-1, 4).T  # byte k of every float, then byte k + 1
    return zlib.compress(np.ascontiguousarray(planes).tobytes(), 9)


def _unpack(blob: bytes, shape: tuple[int, int]) -> np.ndarray:
    planes = np.frombuffer(zlib.decompress(blob), np.uint8).reshape(4, -1)
    cols = np.ascontiguousarray(planes.T).view("<f4").reshape(shape[1], shape[0])
    return np.ascontiguousarray(cols.T, np.float32)


def write_shipped(probs: np.ndarray, key: str, root: Path = SHIPPED_DIR) -> Path:
    """Write ``probs`` as ``root/<key>.f32.z`` and record it in ``root/manifest.json``."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    probs = np.ascontiguousarray(probs, np.float32)
    path = root / f"{key}.f32.z"
    path.write_bytes(_pack(probs))
    man = _manifest(root)
    man[key] = {"file": path.name, "shape": list(probs.shape),
                "sha256": hashlib.sha256(probs.astype("<f4").tobytes()).hexdigest()}
    (root / MANIFEST).write_text(json.dumps({"outcomes": man}, indent=1, sort_keys=True) + "\n")
    return path


def _manifest(root: Path) -> dict:
    try:
        return dict(json.loads((Path(root) / MANIFEST).read_text())["outcomes"])
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def is_shipped(key: str, root: Path | None = SHIPPED_DIR) -> bool:
    """Whether ``root``'s manifest names ``key`` (its file is checked when it is read)."""
    return root is not None and key in _manifest(Path(root))


def read_shipped(key: str, n_rows: int, root: Path | None = SHIPPED_DIR) -> np.ndarray | None:
    """The shipped (n_rows, 3) array of ``key``, or ``None`` (none shipped, another shape, or
    bytes whose sha256 is not the manifest's)."""
    if root is None:
        return None
    entry = _manifest(Path(root)).get(key)
    if not entry or tuple(entry.get("shape", ())) != (n_rows, 3):
        return None
    try:
        probs = _unpack((Path(root) / entry["file"]).read_bytes(), (n_rows, 3))
    except (OSError, ValueError, KeyError, zlib.error):
        return None
    if hashlib.sha256(probs.astype("<f4").tobytes()).hexdigest() != entry.get("sha256"):
        return None
    return probs


def verify_sample(model, states: np.ndarray, offsets: np.ndarray, probs: np.ndarray, *,
                  rows: int = SAMPLE_ROWS, seed: int | None = None,
                  atol: float = SAMPLE_ATOL) -> float:
    """Recompute ``rows`` random rows of ``probs`` from scratch with ``model``; return the
    largest absolute difference (a shipped array is used when it is at most ``atol``)."""
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(probs.shape[0], size=min(rows, probs.shape[0]), replace=False))
    fresh = model.predict_states(states, offsets, rows=pick, workers=1)
    return float(np.max(np.abs(fresh.astype(np.float64) - probs[pick]))) if len(pick) else 0.0
