"""No command writes into the checkout (issue 23): the README's commands run from another
directory leave every file of the repository as it was; new recordings go to the user's
cassettes, and the shipped ones stay read-only inputs."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.cli import app

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "cassettes" / "demo"
#: What a checkout holds besides its files (build and tool outputs, virtual environments).
SKIP = (".git", ".venv", ".venv-ci", "__pycache__", ".pytest_cache", ".ruff_cache",
        ".hypothesis", "build", "dist")


def _snapshot() -> dict[str, str]:
    out = {}
    for p in sorted(REPO.rglob("*")):
        rel = p.relative_to(REPO)
        if any(part in SKIP or part.endswith(".egg-info") for part in rel.parts) or \
                not p.is_file():
            continue
        out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo data")
def test_the_readme_commands_leave_the_checkout_as_it_was(tmp_path, monkeypatch):
    from harness.paths import cassettes_dir
    from harness.testing.fake_server import FakeServer

    before = _snapshot()
    monkeypatch.chdir(tmp_path)  # another directory
    runner = CliRunner()
    demo = ["--data", str(DEMO / "data"), "--keyframes-file", str(DEMO / "keyframes.csv")]
    # the README's replay of the shipped demo, offline, from the default cassette directory
    res = runner.invoke(app, ["run", "--models", "mock-*", "--strategies", "base", "--offline",
                              "--quiet", "--keyframes", "4", "--workers", "1", *demo])
    assert res.exit_code == 0, res.output
    # a live recording with the default cassette directory: into the user's cassettes
    with FakeServer() as srv:
        reg = tmp_path / "models.yaml"
        reg.write_text(f"""models:
  - name: mock-assertive
    litellm_model: openai/mock-assertive
    api_base: {srv.base_url}
    api_key_env: null
    params: {{temperature: 0.0, max_tokens: 64}}
    prices: {{input: 0.0, output: 0.0}}
    mock: true
""")
        res = runner.invoke(app, ["run", "--models", "mock-assertive", "--strategies", "hsn",
                                  "--references", "hold", "--keyframes", "4", "--registry",
                                  str(reg), "--no-cache", "--quiet", "--workers", "1", *demo])
        assert res.exit_code == 0, res.output
        assert srv.stats.requests > 0  # another endpoint than the shipped recordings': live
    mine = cassettes_dir() / "mock-assertive.jsonl.gz"
    assert mine.exists() and REPO not in mine.parents  # the (test's) user directory
    for cmd in (["policies", "list"], ["models", "list"], ["templates", "list"],
                ["data", "summary", str(DEMO / "data")]):
        assert runner.invoke(app, cmd).exit_code == 0, cmd
    assert _snapshot() == before
