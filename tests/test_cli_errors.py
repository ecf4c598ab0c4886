"""Typical mistakes through the whole CLI (issue 14 "Every refusal"): one line ``error: ...``
naming the offending file, option or name, the documented exit code (harness/exitcodes.py,
README "Exit codes"), never a traceback; ``--debug`` shows one; ``--version``; ``.env``."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from harness import exitcodes
from harness.cli import app

runner = CliRunner()
DEMO = "cassettes/demo/data"
KEYFRAMES = "cassettes/demo/keyframes.csv"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("mistakes")
    binary = d / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x01binary")
    bad = d / "baddata"
    bad.mkdir()
    (bad / "games.csv").write_bytes(b"\xff\xfegame_id\n")
    (bad / "frames.csv").write_text("game_id,frame\n")
    return {"missing": str(d / "missing"), "binary": str(binary), "bad": str(bad),
            "out": str(d / "out")}


def _run_args(*extra: str) -> list[str]:
    return ["run", "--offline", "--data", DEMO, "--keyframes-file", KEYFRAMES, *extra]


#: (id, argv with {placeholders}, exit code, substrings the one line must contain)
MISTAKES = [
    ("unknown option", ["--versio"], exitcodes.USAGE, ["--versio", "--version"]),
    ("unknown command", ["rum"], exitcodes.USAGE, ["rum", "run"]),
    ("unknown template", ["templates", "show", "hsm"], exitcodes.USAGE,
     ["'hsm'", "did you mean hsn"]),
    ("unknown template, render", ["templates", "render", "hsm"], exitcodes.USAGE,
     ["'hsm'", "did you mean hsn"]),
    ("bad role", ["templates", "render", "hsn", "--role", "pedestrian"], exitcodes.USAGE,
     ["--role", "pedestrian"]),
    ("missing templates dir after the sub-command",
     ["templates", "list", "--templates", "{missing}"], exitcodes.USAGE,
     ["--templates", "{missing}"]),
    ("missing templates dir before the sub-command",
     ["templates", "--templates", "{missing}", "list"], exitcodes.USAGE,
     ["--templates", "{missing}"]),
    ("missing validate target", ["templates", "validate", "{missing}"], exitcodes.USAGE,
     ["{missing}"]),
    ("unknown policy", ["match", "robot-netural", "hold"], exitcodes.USAGE,
     ["robot-netural", "did you mean robot-neutral"]),
    ("unknown conditions", ["match", "hold", "hold", "--conditions", "papr"], exitcodes.USAGE,
     ["--conditions", "papr", "did you mean paper"]),
    ("tournament conditions", ["tournament", "hold", "robot-neutral", "--conditions", "unifrom"],
     exitcodes.USAGE, ["--conditions", "did you mean uniform"]),
    ("out of range", ["tournament", "hold", "robot-neutral", "--games", "0"], exitcodes.USAGE,
     ["--games"]),
    ("missing data dir", ["data", "verify", "{missing}"], exitcodes.USAGE, ["{missing}"]),
    ("binary data file", ["data", "summary", "{bad}"], exitcodes.USAGE,
     ["{bad}/games.csv:1", "UTF-8"]),
    ("binary registry", ["models", "list", "--registry", "{binary}"], exitcodes.USAGE,
     ["{binary}", "UTF-8"]),
    ("unknown model", ["models", "list", "--models", "mock-asertive"], exitcodes.USAGE,
     ["mock-asertive", "mock-assertive"]),
    ("missing run dir", ["leaderboard", "{missing}"], exitcodes.USAGE, ["{missing}"]),
    ("missing norms data", ["norms", "frames", "{missing}", "--out", "{out}"], exitcodes.USAGE,
     ["{missing}"]),
    ("missing outcome model", ["outcome", "info", "--model", "{missing}"], exitcodes.USAGE,
     ["--model", "{missing}"]),
    ("unknown rl agent", ["rl", "info", "no-such-agent"], exitcodes.USAGE, ["no-such-agent"]),
    ("missing answers file", ["parse", "{missing}", "--out", "{out}"], exitcodes.USAGE,
     ["{missing}"]),
    ("unknown play mode", ["play", "--mode", "sol"], exitcodes.USAGE,
     ["--mode", "did you mean solo"]),
    ("missing view dir", ["view", "{missing}"], exitcodes.USAGE, ["{missing}"]),
    ("missing env file", ["--env-file", "{missing}", "models", "list"], exitcodes.USAGE,
     ["--env-file", "{missing}"]),
    ("binary env file", ["--env-file", "{binary}", "models", "list"], exitcodes.USAGE,
     ["{binary}", "UTF-8"]),
    ("keyframe shortage", ["data", "keyframes", DEMO, "--count", "100000", "--out", "{out}"],
     exitcodes.FAILED, ["100000", "--allow-fewer"]),
    ("run: unknown strategy", _run_args("--models", "mock-assertive", "--strategies", "hsm"),
     exitcodes.USAGE, ["'hsm'", "did you mean hsn"]),
    ("run: record mode", _run_args("--record-mode", "bogus"), exitcodes.USAGE,
     ["--record-mode"]),
    ("run: negative budget", _run_args("--max-cost", "-1"), exitcodes.USAGE, ["--max-cost"]),
    ("run: unknown model", _run_args("--models", "mock-asertive"), exitcodes.USAGE,
     ["mock-asertive", "did you mean 'mock-assertive'"]),
    ("run: unknown strategy, no models", _run_args("--models", "none", "--strategies", "bogus"),
     exitcodes.USAGE, ["'bogus'"]),
]


def _ids(case) -> str:
    return case.id if hasattr(case, "values") else case[0]


@pytest.mark.parametrize("name,argv,code,needles", MISTAKES, ids=[_ids(c) for c in MISTAKES])
def test_a_mistake_is_one_line_with_the_documented_code(files, name, argv, code, needles):
    argv = [a.format(**files) for a in argv]
    res = runner.invoke(app, argv)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == code, (res.exit_code, res.output)
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1 and len(lines) == 1, res.stderr
    for needle in needles:
        assert needle.format(**files) in errors[0], errors[0]


def test_exit_codes_are_the_documented_ones():
    from pathlib import Path

    import harness.api as api

    assert (exitcodes.OK, exitcodes.FAILED, exitcodes.USAGE, exitcodes.BUDGET) == (0, 1, 2, 3)
    assert api.exitcodes is exitcodes  # the library returns the same codes, defined once
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Exit codes", 1)[1].split("\n## ", 1)[0]
    for code in exitcodes.MEANINGS:
        assert f"| {code} |" in section, code


def test_version():
    from harness import __version__

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"harness {__version__}"


def test_an_unexpected_error_is_one_line_and_debug_shows_the_traceback(monkeypatch):
    import harness.providers.registry as registry

    def boom(*a, **k):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(registry, "load_registry", boom)
    res = runner.invoke(app, ["models", "list"])
    assert res.exit_code == exitcodes.FAILED and "Traceback" not in res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: RuntimeError: boom second line")
    assert "--debug" in lines[0]
    res = runner.invoke(app, ["--debug", "models", "list"])
    assert isinstance(res.exception, RuntimeError)  # re-raised: python prints the traceback


def test_debug_shows_the_traceback_of_a_refusal():
    res = runner.invoke(app, ["--debug", "templates", "show", "hsm"])
    assert res.exit_code == exitcodes.USAGE
    assert "Traceback" in res.stderr and "UnknownTemplateError" in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("error: unknown template 'hsm'")


def test_strategy_and_template_ids_are_case_insensitive():
    from harness.prompts import resolve_strategies

    assert resolve_strategies("HSN,Base,PAPER") == ["hsn", "base", "scot", "ra"]
    res = runner.invoke(app, ["templates", "show", "HSN"])
    assert res.exit_code == 0 and "id:          hsn" in res.stdout
    res = runner.invoke(app, ["templates", "render", "Ra", "--role", "VEH", "--json"])
    assert res.exit_code == 0 and '"template_id": "ra"' in res.stdout


def test_templates_option_after_the_sub_command(tmp_path):
    (tmp_path / "extra.md.j2").write_text('---\nid: extra\nversion: "1"\ndescription: "x"\n'
                                          'snapshot: standard\n---\nHello {{ self_role }}\n')
    for argv in (["templates", "list", "--json", "--templates", str(tmp_path)],
                 ["templates", "show", "extra", "--templates", str(tmp_path)],
                 ["templates", "render", "extra", "--templates", str(tmp_path)],
                 ["templates", "validate", "--templates", str(tmp_path)]):
        res = runner.invoke(app, argv)
        assert res.exit_code == 0, (argv, res.output)
        assert "extra" in res.output or "ok:" in res.output


@pytest.fixture
def clean_env():
    names = ("HARNESS_T_PROVIDER_API_KEY", "HARNESS_T_OTHER", "T_DOTENV_PROVIDER_KEY",
             "T_DOTENV_OTHER", "T_DOTENV_SHORT")
    saved = {n: os.environ.get(n) for n in names}
    yield
    for n, v in saved.items():
        if v is None:
            os.environ.pop(n, None)
        else:
            os.environ[n] = v


def test_dotenv_in_the_working_directory_is_read_and_its_keys_are_secrets(
        tmp_path, monkeypatch, clean_env):
    from harness.providers.secrets import scrub

    monkeypatch.delenv("HARNESS_NO_DOTENV", raising=False)
    monkeypatch.chdir(tmp_path)
    os.environ["T_DOTENV_OTHER"] = "from-the-environment"
    (tmp_path / ".env").write_text(
        "T_DOTENV_PROVIDER_KEY=planted-dotenv-key-0123456789\n"
        "this line is not an assignment\n"
        "T_DOTENV_OTHER=from-the-file\n"
        "T_DOTENV_SHORT=True\n")
    res = runner.invoke(app, ["templates", "list", "--json"])
    assert res.exit_code == 0, res.output
    assert os.environ["T_DOTENV_PROVIDER_KEY"] == "planted-dotenv-key-0123456789"
    assert os.environ["T_DOTENV_OTHER"] == "from-the-environment"  # the environment wins
    assert f"{tmp_path / '.env'}:2" in res.stderr and "skipped" in res.stderr
    masked = scrub("the key planted-dotenv-key-0123456789 and the word True")
    assert "planted-dotenv" not in masked and "0123456789" not in masked
    assert masked.endswith("the word True")  # short values are not secrets
    os.environ.pop("T_DOTENV_PROVIDER_KEY")
    monkeypatch.setenv("HARNESS_NO_DOTENV", "1")
    assert runner.invoke(app, ["templates", "list", "--json"]).exit_code == 0
    assert "T_DOTENV_PROVIDER_KEY" not in os.environ


def test_llm_policy_strategy_is_case_insensitive_and_suggests():
    from harness.policies import PolicyContext, resolve
    from harness.prompts import UnknownTemplateError, load_registry

    class Setup:
        templates = load_registry()

        def llm_policy(self, model, strategy):
            return (model, strategy)

    ctx = PolicyContext()
    ctx.llm = Setup()
    assert resolve("llm:m/HSN", ctx) == ("m", "hsn")
    with pytest.raises(UnknownTemplateError, match="did you mean hsn"):
        resolve("llm:m/hsm", ctx)
