from __future__ import annotations

from typer.testing import CliRunner

from harness.commands.models import app
from harness.providers.fake_server import FakeServer


def _registry(tmp_path, base_url):
    p = tmp_path / "models.yaml"
    p.write_text(
        "models:\n"
        f"  - {{name: local, litellm_model: openai/mock-cautious, api_base: '{base_url}', api_key_env: null}}\n"
        "  - {name: paid, litellm_model: openai/gpt-x, api_base: 'http://127.0.0.1:9/v1', api_key_env: HARNESS_CLI_KEY}\n"
    )
    return p


def test_list_never_prints_keys(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESS_CLI_KEY", "sk-cli-secret-999")
    with FakeServer() as srv:
        r = CliRunner().invoke(app, ["list", "-r", str(_registry(tmp_path, srv.base_url))])
    assert r.exit_code == 0, r.output
    assert "local" in r.output and "HARNESS_CLI_KEY" in r.output and "set" in r.output
    assert "sk-cli-secret-999" not in r.output


def test_check_reports_missing_variable_and_reachability(tmp_path, monkeypatch):
    monkeypatch.delenv("HARNESS_CLI_KEY", raising=False)
    with FakeServer() as srv:
        reg = _registry(tmp_path, srv.base_url)
        ok = CliRunner().invoke(app, ["check", "local", "-r", str(reg), "--timeout", "1"])
        assert ok.exit_code == 0, ok.output
        assert "yes" in ok.output and srv.stats.models_requests == 1
        bad = CliRunner().invoke(app, ["check", "paid", "-r", str(reg), "--timeout", "0.5"])
    assert bad.exit_code == 1
    assert "MISSING" in bad.output and "HARNESS_CLI_KEY" in bad.output and "NO" in bad.output


def test_check_bad_registry_exit_2(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("models: [{name: a}]\n")
    r = CliRunner().invoke(app, ["check", "all", "-r", str(p)])
    assert r.exit_code == 2 and "litellm_model" in r.output
