"""``--config`` files take YAML lists where the command line takes comma-separated names
(issue 33 item 7): ``strategies: [hsn, base]``."""

from __future__ import annotations

import pytest

from harness.openloop.config import ConfigError, load_config_file


def test_yaml_lists_are_the_comma_separated_selectors(tmp_path):
    f = tmp_path / "run.yaml"
    f.write_text("run:\n  models: [mock-assertive, mock-cautious]\n  strategies: [hsn, base]\n"
                 "  references:\n    - hold\n    - robot-neutral\n")
    cfg = load_config_file(f)
    assert (cfg.models, cfg.strategies, cfg.references) == (
        "mock-assertive,mock-cautious", "hsn,base", "hold,robot-neutral")
    assert load_config_file(f, {"strategies": "ra"}).strategies == "ra"  # the command wins


def test_a_list_of_non_names_is_refused_naming_the_field(tmp_path):
    f = tmp_path / "run.yaml"
    f.write_text("strategies: [hsn, {a: 1}]\n")
    with pytest.raises(ConfigError, match="strategies"):
        load_config_file(f)


def test_the_run_reads_the_lists(tmp_path):
    """The plan selects exactly the listed conditions (a dry run: nothing played)."""
    from openloop_helpers import DEMO
    from typer.testing import CliRunner

    from harness.cli import app

    f = tmp_path / "run.yaml"
    f.write_text(f"models: [mock-assertive, mock-cautious]\nstrategies: [hsn, base]\n"
                 f"references: [hold]\noffline: true\ndata: {DEMO / 'data'}\n"
                 f"keyframes_file: {DEMO / 'keyframes.csv'}\nkeyframes: 2\n"
                 f"run_dir: {tmp_path / 'run'}\n")
    res = CliRunner().invoke(app, ["run", "--config", str(f), "--dry-run"])
    assert res.exit_code == 0, res.output
    for agent in ("mock-assertive/hsn", "mock-assertive/base", "mock-cautious/hsn",
                  "mock-cautious/base"):
        assert agent in res.output
    assert "/scot" not in res.output and "/ra " not in res.output
    # 4 conditions x 2 keyframes x 4 decisions per keyframe (Methods 4.2)
    assert "32 calls planned" in " ".join(res.output.split())
