import math

import numpy as np
import pytest

from harness.norms.outcome_model import DEFAULT_MODEL_DIR, load_outcome_model

pytestmark = pytest.mark.skipif(not (DEFAULT_MODEL_DIR / "metadata.json").is_file(),
                                reason=f"no shipped outcome model in {DEFAULT_MODEL_DIR} yet "
                                       "(train it with `harness outcome train`)")


def test_shipped_model_loads_with_metadata():
    m = load_outcome_model()
    meta = m.metadata
    for key in ("dataset", "split", "training", "metrics", "v_mean", "entropy_threshold",
                "paper_entropy_threshold", "code_version", "torch_version", "model_hash"):
        assert key in meta, key
    assert m.temperature == 4.0
    assert m.paper_entropy_threshold == 5.27
    assert math.isfinite(m.entropy_threshold) and 0 < m.entropy_threshold < 30
    assert 1.0 < m.v_mean < 6.0
    assert meta["metrics"]["overall"]["accuracy"] > 0.5
    assert sum(f.stat().st_size for f in DEFAULT_MODEL_DIR.iterdir()) < 2_000_000
    p = m.predict_windows(np.zeros((4, 20, 8), np.float32))
    np.testing.assert_allclose(p.sum(1), 1, atol=1e-5)


def test_cli_info_and_frames(tmp_path, sep_ds):
    from typer.testing import CliRunner

    from harness.commands.norms import app as norms_app
    from harness.commands.outcome import app as outcome_app
    from harness.data import write_dataset

    r = CliRunner().invoke(outcome_app, ["info"])
    assert r.exit_code == 0 and '"v_mean"' in r.output
    write_dataset(sep_ds, tmp_path / "data")
    ids = f"{sep_ds.game_id[0]},{sep_ds.game_id[2]}"
    r = CliRunner().invoke(norms_app, ["frames", str(tmp_path / "data"), "--games", ids,
                                       "--out", str(tmp_path / "f.csv")])
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0].startswith("game_id,frame,t,p_ped")
    assert len(lines) == 1 + sep_ds.n_frames[0] + sep_ds.n_frames[2]
    r = CliRunner().invoke(norms_app, ["frames", str(tmp_path / "data"), "--games", "nope",
                                       "--out", str(tmp_path / "g.csv")])
    assert r.exit_code == 2 and "nope" in r.output
