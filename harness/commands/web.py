"""``harness play`` (the game in the browser) and ``harness view RUN_DIR`` (the run viewer).

Both serve on 127.0.0.1 by default; ``--host`` serves a lab with an access token (docs/web.md).
Heavy imports happen inside the commands.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from harness import exitcodes
from harness.commands.common import choice, fail

MODES = ("solo", "pair", "human-human", "human-ai")


def _fail(msg: str, code: int = exitcodes.USAGE):
    fail(msg, code)


def play(
    mode: str = typer.Option("solo", "--mode", help="solo (a person vs --opponent) | pair (two "
                             "people, a lobby) | human-human (Methods 4.1) | human-ai (Methods "
                             "4.4, Supp. Note 2.2)."),
    data: Path | None = typer.Option(None, "--data", help="data directory the games are "
                                     "appended to (default: $HARNESS_DATA_DIR/played)."),
    opponent: str = typer.Option("robot-neutral", "--opponent", help="solo: the opponent's "
                                 "registry name (hold, robot-*, proxy:ID, student:..., rl:...)."),
    role: str = typer.Option("random", "--role", help="solo: the person's role: ped | veh | "
                             "random."),
    group: int = typer.Option(1, "--group", help="protocol modes: the group number (ids "
                              "H07-1.. / C07-1..)."),
    agents: str | None = typer.Option(None, "--agents", help="human-ai: the four agents, "
                                      "base=NAME,scot=NAME,ra=NAME,hsn=NAME (or four names in "
                                      "that order)."),
    consent: Path | None = typer.Option(None, "--consent", help="protocol modes: a text file "
                                        "with the consent text participants must accept."),
    pairing_text: Path | None = typer.Option(None, "--pairing-text", help="what participants "
                                             "are told about pairing (default: the paper's "
                                             "scheme)."),
    practice: int = typer.Option(2, "--practice", help="protocol modes: practice games per "
                                 "participant before the first trial (not recorded)."),
    seed: int = typer.Option(0, "--seed", help="seeds schedules, conditions and roles."),
    session: str | None = typer.Option(None, "--session", help="label written into every game "
                                       "(default: the protocol and group, or the start time)."),
    port: int = typer.Option(8765, "--port", help="port (0 = any free port)."),
    host: str = typer.Option("127.0.0.1", "--host", help="address to serve on (default "
                             "loopback only). Any other address is lab mode: other computers "
                             "connect with the access token in the printed URL (docs/web.md)."),
    allow_host: list[str] = typer.Option([], "--allow-host", help="lab mode: another name "
                                         "the server is reached by (a DNS name); repeatable."),
    speed: float = typer.Option(1.0, "--speed", help="clock rate: simulated frames per 50 ms "
                                "(1 = real time; >1 only for demos and tests)."),
    countdown: float = typer.Option(5.0, "--countdown", help="countdown before a game, s "
                                    "(Methods 4.1: 5)."),
    feedback: float = typer.Option(3.5, "--feedback", help="outcome and score on screen, s "
                                   "(Methods 4.1: 3.5)."),
    break_s: float = typer.Option(60.0, "--break", help="break between blocks, s (Methods "
                                  "4.1: 60)."),
    game_config: Path | None = typer.Option(None, "--game-config", help="game constants YAML."),
) -> None:
    """Serve the game: people play in the browser, the server simulates and records."""
    from harness.policies.registry import UnknownPolicy
    from harness.web.live import Timing
    from harness.web.modes import PairMode, PlayContext, SoloMode
    from harness.web.protocol import DEFAULT_CONSENT, PAIRING_TEXT, ProtocolMode

    mode = choice("--mode", mode, MODES)
    role = choice("--role", role, ("ped", "veh", "random"))
    if speed <= 0 or min(countdown, feedback, break_s) < 0:
        _fail("--speed must be > 0 and --countdown/--feedback/--break >= 0")
    if not 0 <= port <= 65535:
        _fail(f"--port {port}: expected 0..65535")
    config, texts, agent_map, policies = _check_play_options(
        mode, opponent, agents, consent, pairing_text, game_config)
    recorder = _open_recorder(data)
    try:
        timing = Timing(speed, countdown, feedback, break_s)
        if session is None and mode in ("human-human", "human-ai"):
            session = f"{mode}-g{group:02d}"
        ctx = PlayContext(recorder, timing, config, policies, session or "", seed)
        if mode == "solo":
            m = SoloMode(ctx, opponent, role)
        elif mode == "pair":
            m = PairMode(ctx)
        else:
            if consent is None:
                typer.echo("warning: no --consent FILE: participants see a placeholder text",
                           err=True)
            m = ProtocolMode(ctx, mode, group, agents=agent_map,
                             consent=texts.get("consent", DEFAULT_CONSENT),
                             pairing_text=texts.get("pairing", PAIRING_TEXT), practice=practice)
    except (ValueError, UnknownPolicy) as exc:
        recorder.close()
        _fail(str(exc))
    _serve_play(m, recorder, mode, host, port, tuple(allow_host))


def _check_play_options(mode, opponent, agents, consent, pairing_text, game_config):
    """Every option checked before anything is written: (config, texts, agents, policies)."""
    from harness.game import load_game_config
    from harness.policies.registry import PolicyContext, UnknownPolicy, resolve
    from harness.web.protocol import parse_agents

    try:
        config = load_game_config(game_config)
        texts = {}
        for name, path in (("consent", consent), ("pairing", pairing_text)):
            if path is not None:
                try:
                    texts[name] = path.read_text(encoding="utf-8").strip()
                except OSError as exc:
                    raise ValueError(f"{path}: {exc.strerror}") from None
        agent_map = parse_agents(agents) if mode == "human-ai" and agents else None
        if mode == "human-ai" and agent_map is None:
            raise ValueError("--mode human-ai needs --agents (the four distilled agents, "
                             "e.g. base=student:hum,scot=student:h1-2,ra=student:h1-4,"
                             "hsn=student:h1-6)")
        policies = PolicyContext(config=config)
        for name in ([opponent] if mode == "solo" else []) + list((agent_map or {}).values()):
            resolve(name, policies)
    except (ValueError, UnknownPolicy) as exc:
        _fail(str(exc))
    return config, texts, agent_map, policies


def _open_recorder(data: Path | None):
    """The data directory, locked (one writer), or a one-line refusal."""
    from harness.locks import DirectoryLocked
    from harness.paths import data_dir
    from harness.web.recorder import DataRecorder

    out = data or (data_dir() / "played")
    try:
        return DataRecorder(out)
    except (ValueError, DirectoryLocked) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{out}: {exc.strerror or exc}")


def _qr(text: str) -> str:
    """``text`` as a QR code drawn with block characters (a phone's camera reads it off the
    experimenter's screen)."""
    import io

    import qrcode

    qr = qrcode.QRCode(border=2, error_correction=qrcode.constants.ERROR_CORRECT_M)
    qr.add_data(text)
    out = io.StringIO()
    qr.print_ascii(out=out, invert=True)
    return out.getvalue()


def _serve_play(m, recorder, mode: str, host: str, port: int, allow_host: tuple[str, ...]):
    from harness.web.guard import is_default_host, new_token
    from harness.web.server import play_app, serve

    token = None if is_default_host(host) else new_token()

    def ready(url: str) -> None:
        typer.echo(f"harness play ({mode}) on {url} — recording to {recorder.path} "
                   f"({len(recorder.records)} games so far); Ctrl-C stops", err=True)
        if token:
            typer.echo("lab mode: every computer opens the URL above (it carries the access "
                       "token; keep it among the experimenters), or scans this QR code of it:",
                       err=True)
            typer.echo(_qr(url), err=True)

    def event(line: str) -> None:
        typer.echo(f"[{time.strftime('%H:%M:%S')}] {line}", err=True)

    try:
        serve(play_app(m, on_event=event), port, ready, host=host, token=token,
              allow_hosts=allow_host)
    except OSError as exc:
        _fail(str(exc))
    finally:
        recorder.close()


def view(
    run_dir: Path = typer.Argument(..., help="an open-loop run directory, or a data-set "
                                   "directory of games (a tournament's, people's)."),
    data: Path | None = typer.Option(None, "--data", help="the data the run used (default: "
                                     "the default synthetic population)."),
    games: Path | None = typer.Option(None, "--games", help="a data-set directory of games to "
                                      "replay beside the run."),
    outcome_model: Path | None = typer.Option(None, "--outcome-model", help="outcome model "
                                              "directory (default: the shipped one)."),
    templates: Path | None = typer.Option(None, "--templates", help="extra template "
                                          "directory."),
    port: int = typer.Option(8766, "--port", help="port (0 = any free port)."),
    host: str = typer.Option("127.0.0.1", "--host", help="address to serve on (default "
                             "loopback only; any other: lab mode with an access token)."),
    allow_host: list[str] = typer.Option([], "--allow-host", help="lab mode: another name "
                                         "the server is reached by (a DNS name); repeatable."),
) -> None:
    """Serve a read-only viewer of a run: leaderboard, keyframes, prompts, answers, games."""
    from harness.web.server import one_torch_thread

    one_torch_thread()  # before the outcome model runs (keyframe pages: one thread is faster)
    try:
        app, note = build_view_app(run_dir, data=data, games=games,
                                   outcome_model=outcome_model, templates=templates)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    from harness.web.guard import is_default_host, new_token
    from harness.web.server import serve

    def ready(url: str) -> None:
        typer.echo(f"harness view on {url} — {note}; Ctrl-C stops", err=True)

    try:
        serve(app, port, ready, host=host, token=None if is_default_host(host) else new_token(),
              allow_hosts=tuple(allow_host))
    except OSError as exc:
        _fail(str(exc))


def build_view_app(run_dir: Path, *, data: Path | None = None, games: Path | None = None,
                   outcome_model: Path | None = None, templates: Path | None = None,
                   viewer_url: str = "/"):
    """The viewer application and a one-line description (also used by the tests).

    Raises:
        ValueError / FileNotFoundError: with a message naming the directory.
    """
    from harness.data.io import load_dataset
    from harness.web.server import view_app
    from harness.web.viewdata import GamesView, RunView, TournamentView

    def open_games(path: Path):
        head = (path / "games.csv").read_text("utf-8").split("\n", 1)[0].split(",")
        if "game_id" not in head and {"ped", "veh", "terminal_frame"} <= set(head):
            return TournamentView(path)
        return GamesView(load_dataset(path))

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a directory")
    games_view = open_games(Path(games)) if games is not None else None
    if (run_dir / "games.csv").exists() and not (run_dir / "results.jsonl").exists():
        gv = open_games(run_dir)
        return view_app(None, gv), f"{len(gv)} games of {gv.name}"
    if not (run_dir / "manifest.json").exists():
        raise FileNotFoundError(f"{run_dir}: neither a run directory (manifest.json) nor a data "
                                "set (games.csv)")

    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session
    from harness.openloop.manifest import read_manifest
    from harness.openloop.rollout import Cadence
    from harness.paths import cache_dir
    from harness.prompts import load_registry
    from harness.report import build_leaderboard
    from harness.report.html import to_html

    manifest = read_manifest(run_dir)
    if data is None and manifest.data.path and (Path(manifest.data.path) / "games.csv").exists():
        data = Path(manifest.data.path)  # where the run read its data (its manifest says)
    if data is None:
        data = session.default_data_path()
        if not (data / "games.csv").exists():
            raise FileNotFoundError(f"{run_dir}: give the run's data with --data DIR (the "
                                    f"manifest's {manifest.data.path or 'data path'} is not "
                                    "there, and the default synthetic population is not "
                                    "generated)")
    dataset = load_dataset(data)
    want = manifest.data_hash
    if want and want != dataset.content_hash():
        name = manifest.data.name
        raise ValueError(f"{data}: not the data {run_dir} ran on (the run used {name!r}, hash "
                         f"{want[:12]}); give it with --data DIR")
    from harness.commands.common import outcome_progress

    model = load_outcome_model(outcome_model)
    with outcome_progress(dataset, model, cache_dir() / "outcomes") as update:
        open_loop_data = session.prepare_data(  # on the run's decision clock
            dataset, model, cache=cache_dir() / "outcomes", progress=update,
            cadence=Cadence.from_manifest(manifest))
    run = RunView(run_dir, open_loop_data, session.make_predictor(model),
                  load_registry(templates))
    report = None
    if run.board_source == "recomputed":  # no leaderboard.json: an interrupted run
        lb = build_leaderboard(run.results, run.decisions, run_info=run.info)
        run.set_leaderboard(lb)
        report = to_html(lb, viewer_url=viewer_url)
    elif (run_dir / "report.html").exists():
        report = (run_dir / "report.html").read_text("utf-8")
    return (view_app(run, games_view, report),
            f"{len(run.results)} results of {len(run.facets()['agent'])} agents on "
            f"{dataset.name}; leaderboard {run.board_source}")
