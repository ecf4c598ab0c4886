"""``harness templates render --data DIR --game G --frame F`` computes the outcome model on its
game only (issue 33), and renders what the whole data set's outputs give."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from harness.commands.templates import app

DEMO = Path(__file__).resolve().parents[2] / "cassettes" / "demo" / "data"


def test_render_of_a_recorded_game_computes_only_that_game(monkeypatch):
    from harness.data.io import load_dataset
    from harness.norms.outcome_model import OutcomeModel, load_outcome_model
    from harness.openloop.session import context_at, prepare_data
    from harness.prompts import load_registry

    ds = load_dataset(DEMO)
    game = str(ds.game_id[3])
    frame = int(ds.n_frames[3]) // 2
    rows: list[int] = []
    real = OutcomeModel.predict_states

    def counted(self, states, *args, **kwargs):
        rows.append(len(states))
        return real(self, states, *args, **kwargs)

    monkeypatch.setattr(OutcomeModel, "predict_states", counted)
    res = CliRunner().invoke(app, ["render", "hsn", "--data", str(DEMO), "--game", game,
                                   "--frame", str(frame), "--role", "veh", "--json"])
    assert res.exit_code == 0, res.output
    assert rows and max(rows) == int(ds.n_frames[3])  # its game's frames, not the set's 6,407
    # the same prompt as from the whole data set's outputs
    monkeypatch.setattr(OutcomeModel, "predict_states", real)
    full = prepare_data(ds, load_outcome_model(), cache=None)
    want = load_registry().render("hsn", context_at(full, game, frame, "veh"))
    assert json.loads(res.output)["messages"] == json.loads(json.dumps(list(want.messages)))
