"""The outcome prediction model (Supp. Note 6; Methods 4.2): network, inference, save/load.

Architecture (Supp. Note 6.2, Fig. S11): a two-layer LSTM (input 8, hidden 128, dropout 0.2
between the layers) reads a 20-frame window in temporal order; the final layer's hidden state
at the last step goes through Linear(128, 64) -> ReLU -> Dropout(0.1) -> Linear(64, 3), giving
logits z for (P, V, C) = (ped_first, veh_first, collision) (:data:`harness.types.OUTCOME_CLASSES`).
Inference uses the temperature-scaled softmax p = softmax(z / T), T = 4 (Methods 4.2).

A model directory holds ``weights.npz`` (float32 state dict), ``scaler.json`` (the fitted
standardisation) and ``metadata.json`` (data set, split, metrics, ``v_mean``, entropy
thresholds, versions). The project ships one in ``harness/resources/outcome_model/``;
:func:`load_outcome_model` loads it by default.

Loading, hashing and reading the metadata need no torch: the network
(:class:`~harness.norms.outcome_net.OutcomeNet`) is built from the weights on the first forward
pass, so a run whose reference results and recorded-frame outputs all come from the cache never
imports torch (about 1 s; docs/benchmarks.md, "Throughput").
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.norms.entropy import PAPER_ENTROPY_THRESHOLD
from harness.norms.features import (
    N_FEATURES,
    WINDOW,
    Scaler,
    state_features,
    window_indices,
)
from harness.norms.outcome_arch import HEAD, HIDDEN, N_CLASSES, state_shapes
from harness.paths import resources_dir

if TYPE_CHECKING:
    from harness.norms.outcome_net import OutcomeNet

#: Inference temperature (Methods 4.2, Supp. Note 6.4).
TEMPERATURE = 4.0
#: Default inference batch size (windows per forward pass).
INFER_BATCH = 512
#: Forward passes of fewer windows are padded to this many for bit-identical rows whatever the
#: batch (CPU GEMM kernels for small batches accumulate in another order: rows of batches
#: under 11 here, under 32 on other machines, differ by ~1e-6 from the same rows in a big
#: batch; docs/decisions.md, "Batch-invariant outcome model").
INVARIANT_BATCH = 64
#: The model shipped with the package.
DEFAULT_MODEL_DIR = resources_dir() / "outcome_model"
WEIGHTS_FILE, SCALER_FILE, METADATA_FILE = "weights.npz", "scaler.json", "metadata.json"


def __getattr__(name: str) -> Any:  # ``from harness.norms.outcome_model import OutcomeNet``
    if name == "OutcomeNet":
        from harness.norms.outcome_net import OutcomeNet

        return OutcomeNet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _state_hash(state: dict[str, np.ndarray], scaler: Scaler, temperature: float) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(np.ascontiguousarray(state[k], np.float32).tobytes())
    h.update(json.dumps(scaler.to_dict(), sort_keys=True).encode())
    h.update(repr(float(temperature)).encode())
    return h.hexdigest()


class OutcomeModel:
    """A trained outcome model with its scaler and metadata, ready for batched inference.

    Attributes:
        net: the :class:`~harness.norms.outcome_net.OutcomeNet` (eval mode; built from
            ``state`` on first use when the model was loaded from a directory).
        scaler: the fitted :class:`~harness.norms.features.Scaler`.
        metadata: the ``metadata.json`` content (dict).
        temperature: inference temperature T (4).
        path: directory the model was loaded from (``None`` if built in memory).
    """

    def __init__(self, net: OutcomeNet | None, scaler: Scaler, metadata: dict | None = None,
                 temperature: float = TEMPERATURE, path: Path | None = None, *,
                 state: dict[str, np.ndarray] | None = None) -> None:
        if net is None and state is None:
            raise ValueError("an outcome model needs its network or its weights (state)")
        self._net = None if net is None else net.eval()
        self._state = state  # float32 weights of a network not built yet
        self.scaler = scaler
        self.metadata = dict(metadata or {})
        self.temperature = float(temperature)
        self.path = path
        #: processes :meth:`predict_states` spreads large requests over (forked, one torch
        #: thread each; 1 = this process only)
        self.workers = 1
        self._hash: str | None = None
        self._mean_t: Any = None  # the scaler as torch tensors (with the network)
        self._scale_t: Any = None

    @property
    def net(self) -> OutcomeNet:
        """The network (built, and torch imported, on first use)."""
        if self._net is None:
            import torch

            from harness.norms.outcome_net import OutcomeNet

            hidden = int(self.metadata.get("hidden", HIDDEN))
            head = int(self.metadata.get("head", HEAD))
            net = OutcomeNet(hidden=hidden, head=head)
            assert self._state is not None
            net.load_state_dict({k: torch.from_numpy(v) for k, v in self._state.items()})
            self._net, self._state = net.eval(), None  # the network holds the weights now
        return self._net

    def _weights(self) -> dict[str, np.ndarray]:
        """The float32 weights by state-dict name (from the network once it is built)."""
        if self._net is None:
            assert self._state is not None
            return self._state
        return {k: v.detach().cpu().numpy().astype(np.float32)
                for k, v in self._net.state_dict().items()}

    # -- identity and metadata -------------------------------------------------------------
    @property
    def hash(self) -> str:
        """sha256 over weights, scaler and temperature (keys caches and manifests)."""
        if self._hash is None:
            self._hash = _state_hash(self._weights(), self.scaler, self.temperature)
        return self._hash

    @property
    def v_mean(self) -> float:
        """v_mean of eq. 2 (mean of alpha*v over the training data set), m/s; 3.0 if unknown."""
        return float(self.metadata.get("v_mean", 3.0))

    @property
    def entropy_threshold(self) -> float:
        """Cumulative-entropy threshold recomputed by the paper's rule for this model (bit·s).

        Falls back to the paper's 5.27 when the metadata has none.
        """
        v = self.metadata.get("entropy_threshold")
        return float(v) if v is not None else PAPER_ENTROPY_THRESHOLD

    @property
    def paper_entropy_threshold(self) -> float:
        """The paper's threshold, 5.27 bit·s (Fig. 3b)."""
        return float(self.metadata.get("paper_entropy_threshold", PAPER_ENTROPY_THRESHOLD))

    # -- inference ---------------------------------------------------------------------------
    def logits_windows(self, windows, batch_size: int = INFER_BATCH, scaled: bool = False,
                       min_batch: int = 0) -> np.ndarray:
        """Raw logits z (B, 3) for windows (B, 20, 8) of unscaled features (float32).

        Args:
            min_batch: pad every forward pass to at least this many windows (zeros, dropped
                from the output), so that a row's logits do not depend on the batch it came
                in (:data:`INVARIANT_BATCH`); 0 = no padding (cheapest for single windows).
        """
        x = np.asarray(windows, np.float32)
        if x.ndim != 3 or x.shape[1:] != (WINDOW, N_FEATURES):
            raise ValueError(f"windows must have shape (B, {WINDOW}, {N_FEATURES}), got {x.shape}")
        import torch

        n = x.shape[0]
        out = np.empty((n, N_CLASSES), np.float32)
        step = max(int(batch_size), int(min_batch), 1)
        net = self.net
        if self._mean_t is None:
            self._mean_t = torch.from_numpy(np.asarray(self.scaler.mean, np.float32))
            self._scale_t = torch.from_numpy(np.asarray(self.scaler.scale, np.float32))
        with torch.inference_mode():
            for s in range(0, n, step):
                part = x[s:s + step]
                k = part.shape[0]
                if k < min_batch:
                    part = np.concatenate([part, np.zeros((min_batch - k, WINDOW, N_FEATURES),
                                                          np.float32)])
                xb = torch.from_numpy(part)
                if not scaled:
                    xb = (xb - self._mean_t) / self._scale_t
                out[s:s + k] = net(xb).numpy()[:k]
        return out

    def predict_windows(self, windows, batch_size: int = INFER_BATCH, scaled: bool = False,
                        temperature: float | None = None, min_batch: int = 0) -> np.ndarray:
        """Outcome probabilities (B, 3) = softmax(z / T) for windows (B, 20, 8) (Methods 4.2).

        Args:
            windows: unscaled features (:func:`harness.norms.features.features`), oldest first.
            batch_size: windows per forward pass.
            scaled: the windows are already standardised with :attr:`scaler`.
            temperature: override T (default the model's, 4); 1 gives the raw softmax.
            min_batch: pad forward passes to at least this many windows (batch-invariant
                rows: :data:`INVARIANT_BATCH`; 0 = no padding).
        """
        z = self.logits_windows(windows, batch_size, scaled, min_batch)
        return softmax(z, self.temperature if temperature is None else temperature)

    def predict_states(self, states, offsets=None, rows=None, batch_size: int = INFER_BATCH,
                       temperature: float | None = None, progress=None,
                       workers: int | None = None) -> np.ndarray:
        """Probabilities for frame rows of whole games.

        Args:
            states: (M, 4) ped_x, ped_v, veh_y, veh_v per frame row, games back to back.
            offsets: (N + 1,) frame-row offsets (``None``: one game).
            rows: rows to predict (default all); the window of each ends at that row.
            progress: called with (rows done, rows) after every chunk.
            workers: processes to spread the rows over (default :attr:`workers`); the rows
                are the same for any number (every forward pass is batch-invariant).

        Returns:
            (R, 3) probabilities (p_P, p_V, p_C) at temperature T.
        """
        s = np.asarray(states)
        if offsets is None:
            offsets = np.array([0, s.shape[0]], np.int64)
        feats = self.scaler.transform(state_features(s))
        rows_all = np.arange(s.shape[0]) if rows is None else np.asarray(rows, np.int64)
        out = np.empty((rows_all.shape[0], N_CLASSES), np.float32)
        chunk = batch_size * 8
        starts = list(range(0, rows_all.shape[0], chunk))
        n = max(1, int(self.workers if workers is None else workers))

        def part(c: int) -> np.ndarray:
            idx = window_indices(offsets, rows_all[c:c + chunk])
            return self.predict_windows(feats[idx], batch_size, scaled=True,
                                        temperature=temperature, min_batch=INVARIANT_BATCH)

        if n > 1 and len(starts) > 1 and _can_fork():
            self.net  # noqa: B018 - built here once: the forked processes inherit it
            results = _forked_map(part, starts, n)
        else:
            results = map(part, starts)
        for c, probs in zip(starts, results, strict=True):
            out[c:c + chunk] = probs
            if progress is not None:
                progress(min(c + chunk, rows_all.shape[0]), rows_all.shape[0])
        return out

    def predict_dataset(self, dataset, temperature: float | None = None) -> np.ndarray:
        """(M, 3) probabilities for every frame row of a :class:`harness.data.Dataset`."""
        return self.predict_states(dataset.states(), dataset.offsets, temperature=temperature)

    # -- persistence -------------------------------------------------------------------------
    def save(self, directory) -> Path:
        """Write weights.npz, scaler.json and metadata.json into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        state = self._weights()
        np.savez_compressed(d / WEIGHTS_FILE, **state)
        self.scaler.save(d / SCALER_FILE)
        meta = dict(self.metadata)
        meta["temperature"] = self.temperature
        meta["model_hash"] = _state_hash(state, self.scaler, self.temperature)
        meta["n_parameters"] = int(sum(v.size for v in state.values()))
        (d / METADATA_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        self.metadata = meta
        self._hash = meta["model_hash"]
        return d


_FORK_FN = None


def _can_fork() -> bool:
    import multiprocessing as mp
    import sys

    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


def _fork_init() -> None:
    import torch

    torch.set_num_threads(1)  # first: a forked OpenMP pool of more threads hangs
    try:  # Linux: die with the parent (a killed run leaves no pool process behind)
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _fork_call(arg):
    return _FORK_FN(arg)


def _forked_map(fn, args: list, n: int):
    """``map(fn, args)`` over ``n`` forked processes (they inherit ``fn``'s data), in order.
    The caller's process stays idle meanwhile: its share would wait on its own torch pool."""
    import multiprocessing as mp

    global _FORK_FN
    _FORK_FN = fn
    try:
        with mp.get_context("fork").Pool(min(n, len(args)), initializer=_fork_init) as pool:
            yield from pool.imap(_fork_call, args)
    finally:
        _FORK_FN = None


def softmax(z, temperature: float = TEMPERATURE) -> np.ndarray:
    """Temperature-scaled softmax over the last axis, exp(z_i/T) / sum_j exp(z_j/T) (Methods 4.2)."""
    z = np.asarray(z, np.float64) / float(temperature)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(axis=-1, keepdims=True)).astype(np.float32)


def load_outcome_model(path=None) -> OutcomeModel:
    """Load a model directory (default: the shipped model ``harness/resources/outcome_model``).

    Raises:
        FileNotFoundError / ValueError: naming the directory and the missing or bad file.
    """
    d = DEFAULT_MODEL_DIR if path is None else Path(path)
    for name in (WEIGHTS_FILE, SCALER_FILE, METADATA_FILE):
        if not (d / name).is_file():
            hint = (" (no shipped model yet: train one with `harness outcome train`)"
                    if path is None else "")
            raise FileNotFoundError(f"outcome model {d}: missing {name}{hint}")
    try:
        meta = json.loads((d / METADATA_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{d / METADATA_FILE}: not valid JSON: {exc}") from exc
    scaler = Scaler.load(d / SCALER_FILE)
    with np.load(d / WEIGHTS_FILE) as z:
        state = {k: np.ascontiguousarray(z[k], np.float32) for k in z.files}
    want = state_shapes(int(meta.get("hidden", HIDDEN)), int(meta.get("head", HEAD)))
    got = {k: tuple(v.shape) for k, v in state.items()}
    if got != want:  # what the network's load_state_dict would refuse, checked without torch
        missing = sorted(set(want) - set(got))
        extra = sorted(set(got) - set(want))
        wrong = sorted(k for k in set(want) & set(got) if want[k] != got[k])
        parts = ([f"missing {', '.join(missing)}"] if missing else []) + \
            ([f"unexpected {', '.join(extra)}"] if extra else []) + \
            [f"{k} has shape {got[k]}, the architecture needs {want[k]}" for k in wrong]
        raise ValueError(f"{d / WEIGHTS_FILE}: weights do not fit the architecture: "
                         + "; ".join(parts))
    model = OutcomeModel(None, scaler, meta, float(meta.get("temperature", TEMPERATURE)), d,
                         state=state)
    stored = meta.get("model_hash")
    if stored and stored != model.hash:
        raise ValueError(f"outcome model {d}: weights/scaler hash {model.hash[:12]} does not "
                         f"match metadata.json model_hash {stored[:12]}")
    return model
