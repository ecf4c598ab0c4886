"""The round-robin tournament of Methods 4.4 (Figs. 4b-c, 5b, S13, S14).

Every ordered pair of policies (A as the pedestrian, B as the vehicle), self-play included,
plays ``games`` complete games; so every unordered pair meets under both role assignments.
All pairings share the same seeded initial conditions (uniform over Supp. Note 1.3's ranges by
default), so differences between pairings are not differences of luck in the draws. Each
pairing's games are appended to ``games.csv`` in the output directory when the pairing ends;
an interrupted tournament resumes with the pairings not yet written. The directory's
``manifest.json`` holds the configuration, and a resume with another configuration is refused.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from harness.closedloop.matches import CONDITION_SETS, PairingResult, play_pairing
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.game.episode import Predictor
from harness.game.scoring import OUTCOME_NAMES
from harness.locks import holds_lock
from harness.types import Policy
from harness.version import __version__

GAMES_FILE = "games.csv"
DECISIONS_FILE = "decisions.jsonl"
MANIFEST_FILE = "manifest.json"
GAME_FIELDS = ("ped", "veh", "game", "ped_x0", "veh_y0", "ped_v0", "veh_v0", "outcome",
               "ped_score", "veh_score", "terminal_frame")


class TournamentConfig(BaseModel):
    """A tournament, validated (every field has the paper's default).

    Attributes:
        policies: registry names, in the order given (at least one; self-play included).
        games: games per ordered pairing (Methods 4.4: 1,000).
        seed: seeds the initial conditions and the policies' randomness.
        conditions: ``uniform`` (Supp. Note 1.3, the paper's round robin) or ``paper`` (the
            nine Table S3 conditions).
        self_play: include A-vs-A pairings (Fig. 5b).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    policies: tuple[str, ...] = Field(min_length=1)
    games: int = Field(1000, ge=1, le=1_000_000)
    seed: int = 0
    conditions: str = "uniform"
    self_play: bool = True

    @field_validator("conditions")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in CONDITION_SETS:
            raise ValueError(f"unknown conditions {v!r}; expected one of "
                             f"{', '.join(CONDITION_SETS)}")
        return v

    @field_validator("policies")
    @classmethod
    def _unique(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        dup = sorted({p for p in v if v.count(p) > 1})
        if dup:
            raise ValueError(f"policy listed twice: {', '.join(dup)}")
        return v

    def pairings(self) -> list[tuple[str, str]]:
        """Ordered pairings (pedestrian, vehicle), row-major over the policies."""
        return [(a, b) for a in self.policies for b in self.policies
                if self.self_play or a != b]

    def identity(self) -> str:
        """Hash of everything that determines the games."""
        blob = json.dumps(self.model_dump(), sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


class TournamentError(ValueError):
    """The output directory belongs to another tournament, or its files are damaged."""


@dataclass
class TournamentGames:
    """Every game of a tournament, as columns (one row per game)."""

    ped: np.ndarray
    veh: np.ndarray
    outcome: np.ndarray  # names
    ped_score: np.ndarray
    veh_score: np.ndarray
    terminal_frame: np.ndarray
    initial: np.ndarray  # (n, 4)

    def __len__(self) -> int:
        return int(self.ped.shape[0])


def read_games(path: Path) -> TournamentGames:
    """Read ``games.csv`` (a torn last line from a kill is dropped).

    Raises:
        TournamentError: a malformed line before the last one (naming file and line).
    """
    rows = []
    if path.exists():
        lines = path.read_text(encoding="utf-8").splitlines()
        for no, line in enumerate(lines[1:], start=2):
            parts = next(csv.reader([line]))
            if len(parts) != len(GAME_FIELDS):
                if no == len(lines):
                    continue
                raise TournamentError(f"{path}:{no}: expected {len(GAME_FIELDS)} fields, got "
                                      f"{len(parts)}")
            rows.append(parts)
    col = {f: [r[i] for r in rows] for i, f in enumerate(GAME_FIELDS)}
    try:
        return TournamentGames(
            np.array(col["ped"], object), np.array(col["veh"], object),
            np.array(col["outcome"], object), np.array(col["ped_score"], float),
            np.array(col["veh_score"], float), np.array(col["terminal_frame"], np.int64),
            np.array([col[k] for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0")],
                     float).T.reshape(-1, 4))
    except ValueError as exc:
        raise TournamentError(f"{path}: bad number: {exc}") from exc


def pairing_identities(config: TournamentConfig, policies: Sequence[Policy],
                       game_config: GameConfig = DEFAULT_CONFIG
                       ) -> tuple[dict[str, dict], dict[str, str]]:
    """``(policy name -> policy identity, "ped|veh" -> pairing identity)`` of every pairing
    (:mod:`harness.closedloop.identity`: policies, initial conditions, seeds, game, code)."""
    from harness.closedloop.identity import pairing_identity, policy_identity

    pols = {p.name: policy_identity(p) for p in policies}
    pairs = {f"{a}|{b}": pairing_identity(pols[a], pols[b], games=config.games,
                                          seed=config.seed, policy_seed=config.seed
                                          + 1000 * (k + 1), conditions=config.conditions,
                                          config=game_config)
             for k, (a, b) in enumerate(config.pairings())}
    return pols, pairs


def _open_dir(out: Path, config: TournamentConfig, policies: dict[str, dict] | None = None,
              pairings: dict[str, str] | None = None,
              log: Callable[[str], None] | None = None) -> None:
    """Create or reopen the directory; the games of pairings whose identity changed (a
    policy's template, model, weights; the game or the code) are dropped, to be played again.
    """
    out.mkdir(parents=True, exist_ok=True)
    man = out / MANIFEST_FILE
    want = {"kind": "tournament", "config": config.model_dump(mode="json"),
            "identity": config.identity(), "code_version": __version__,
            "policies": policies or {}, "pairings": pairings or {}}
    if man.exists():
        try:
            have = json.loads(man.read_text())
        except json.JSONDecodeError as exc:
            raise TournamentError(f"{man}: not valid JSON: {exc}") from exc
        if have.get("identity") != want["identity"]:
            raise TournamentError(
                f"{out} holds another tournament ({have.get('config')}); use another --out "
                "or delete it")
        if pairings is None:
            return
        _drop_changed(out, have, want, log)
        want["created"] = have.get("created")
    else:
        want["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        (out / GAMES_FILE).write_text(",".join(GAME_FIELDS) + "\n")
    tmp = man.with_suffix(".tmp")
    tmp.write_text(json.dumps(want, indent=2) + "\n")
    os.replace(tmp, man)


def _drop_changed(out: Path, have: dict, want: dict, log: Callable[[str], None] | None
                  ) -> None:
    """Remove the games (and decisions) of the pairings whose identity is not the one
    recorded; say which and why."""
    from harness.closedloop.identity import describe_change

    old = have.get("pairings") or {}
    stale = {k for k, v in want["pairings"].items() if old.get(k) != v}
    games = read_games(out / GAMES_FILE)
    played = {f"{a}|{b}" for a, b in zip(games.ped.tolist(), games.veh.tolist(), strict=True)}
    stale &= played
    if not stale:
        return
    names = sorted({n for k in stale for n in k.split("|")})
    why = "; ".join(f"{n}: {describe_change(have.get('policies', {}).get(n), want['policies'][n])}"
                    for n in names if (have.get("policies") or {}).get(n)
                    != want["policies"].get(n))
    if log is not None:
        log(f"{out}: {len(stale)} pairing(s) changed since they were played ("
            f"{why or 'the game or the code'}): their games are played again")
    path = out / GAMES_FILE
    lines = path.read_text(encoding="utf-8").splitlines()
    keep = [ln for ln in lines[1:] if "|".join(next(csv.reader([ln]))[:2]) not in stale]
    path.write_text("\n".join([lines[0], *keep]) + "\n")
    dec = out / DECISIONS_FILE
    if dec.exists():
        order = list(want["pairings"])  # pairing k's game ids start with p{k:03d}-
        rows = [ln for ln in dec.read_text(encoding="utf-8").splitlines()
                if ln.strip() and _decision_pairing(ln, order) not in stale]
        dec.write_text("".join(r + "\n" for r in rows))


def _decision_pairing(line: str, order: list[str]) -> str:
    """``ped|veh`` of a decision record, from its game id (``p{k:03d}-g...``)."""
    try:
        k = int(str(json.loads(line).get("game_id", ""))[1:4])
    except (ValueError, AttributeError):
        return ""
    return order[k] if 0 <= k < len(order) else ""


def _append(path: Path, res: PairingResult) -> None:
    ep, i = res.episode, res.initial
    out = []
    for g in range(len(res.game_id)):
        out.append([res.ped, res.veh, str(res.game_id[g]), repr(float(i[g, 0])),
                    repr(float(i[g, 1])), repr(float(i[g, 2])), repr(float(i[g, 3])),
                    OUTCOME_NAMES[int(ep.outcome[g])] if ep.outcome[g] >= 0 else "running",
                    repr(float(ep.ped_score[g])), repr(float(ep.veh_score[g])),
                    str(int(ep.terminal_frame[g]))])
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(out)
    with path.open("a", encoding="utf-8") as fh:
        fh.write(buf.getvalue())
        fh.flush()
        os.fsync(fh.fileno())


def _append_jsonl(path: Path, rows: list[dict]) -> None:
    with path.open("a", encoding="utf-8") as fh:
        fh.write("".join(json.dumps(r) + "\n" for r in rows))
        fh.flush()
        os.fsync(fh.fileno())


def pairings_left(config: TournamentConfig, out: Path) -> list[tuple[str, str]]:
    """The pairings a run of ``config`` into ``out`` would play (all of them unless ``out``
    holds this tournament); reads only, for the dry run."""
    try:
        have = json.loads((out / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return config.pairings()
    if not isinstance(have, dict) or have.get("identity") != config.identity():
        return config.pairings()
    try:
        done = _done_pairings(read_games(out / GAMES_FILE), config.games)
    except TournamentError:
        return config.pairings()
    return [ab for ab in config.pairings() if ab not in done]


def _done_pairings(games: TournamentGames, n: int) -> set[tuple[str, str]]:
    from collections import Counter

    c = Counter(zip(games.ped.tolist(), games.veh.tolist(), strict=True))
    return {k for k, v in c.items() if v >= n}


@holds_lock("out", "tournament directory")  # one writer: concurrent runs duplicate games
async def run_tournament(config: TournamentConfig, policies: Sequence[Policy], out: Path, *,
                         game_config: GameConfig = DEFAULT_CONFIG,
                         predictor: Predictor | None = None,
                         on_pairing: Callable[[int, int, str, str], None] | None = None,
                         backend: str = "local", address: str | None = None,
                         log: Callable[[str], None] | None = None,
                         on_games: Callable[[int, int], None] | None = None) -> TournamentGames:
    """Play (or resume) a tournament into ``out`` and return all its games.

    Args:
        config: the tournament.
        policies: the resolved policies, in ``config.policies`` order.
        out: the output directory.
        game_config: game constants.
        predictor: the outcome model (LLM policies need it).
        on_pairing: progress hook ``(done, total, ped, veh)`` after each pairing.
        backend: ``local`` (this process) or ``ray``: every pairing a Ray task (on the cluster
            at ``address``, or a local instance), the policies resolved by name in the task;
            the games are written in pairing order, so the directory is the same as a local
            one's. LLM policies play locally only.
        address: the Ray cluster (``ray start --head`` prints it; ``auto``).
        log: one-line messages (a rerun that finds the tournament complete, or resumes it).
        on_games: progress hook ``(games done, games in all)`` as games end (resumed
            pairings count as done).

    Raises:
        BudgetExceeded: ``--max-cost`` was reached (an ``llm:`` policy's
            :class:`~harness.openloop.accounting.LLMSetup`): the pairings played are in
            ``games.csv``, the one being played is dropped (its answers are in the cassettes:
            the same call resumes, replaying them).
        DirectoryLocked: another process is writing ``out``.
        TournamentError: ``out`` holds another tournament (or a malformed games.csv).
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend {backend!r}: expected local or ray")
    if [p.name for p in policies] != list(config.policies):
        raise ValueError("policies must be given in the order of config.policies")
    _open_dir(out, config, *pairing_identities(config, policies, game_config), log)
    path = out / GAMES_FILE
    games = read_games(path)
    done = _done_pairings(games, config.games)
    if log is not None and done:
        n, k = len(config.pairings()), len(done & set(config.pairings()))
        log(f"{out}: complete: all {n} pairings played; nothing to play" if k == n
            else f"{out}: resuming: {k} of {n} pairings played")
    if len(games) and len(done) * config.games != len(games):  # a partly written pairing
        keep = [i for i in range(len(games)) if (games.ped[i], games.veh[i]) in done]
        lines = path.read_text(encoding="utf-8").splitlines()
        path.write_text("\n".join([lines[0], *[lines[i + 1] for i in keep]]) + "\n")
    by_name = {p.name: p for p in policies}
    todo = config.pairings()
    total = len(todo) * config.games
    finished = len(done & set(todo)) * config.games
    if on_games is not None:
        on_games(finished, total)
    if backend == "ray":
        _play_on_ray(config, todo, done, path, game_config, address, on_pairing)
        return read_games(path)
    for k, (a, b) in enumerate(todo):
        if (a, b) not in done:
            # the same seed for every pairing's initial conditions; the policies' randomness
            # is seeded per pairing
            log: list[dict] = []
            step = None if on_games is None else (
                lambda _s, running, base=finished: on_games(base + int((~running).sum()), total))
            res = await play_pairing(by_name[a], by_name[b], config.games,
                                     seed=config.seed + 1000 * (k + 1),
                                     condition_seed=config.seed,
                                     conditions=config.conditions, config=game_config,
                                     predictor=predictor, id_prefix=f"p{k:03d}-", record=False,
                                     decision_log=log, on_step=step)
            if log:
                _append_jsonl(out / DECISIONS_FILE, log)
            _append(path, res)
            finished += config.games
            if on_games is not None:
                on_games(finished, total)
        if on_pairing is not None:
            on_pairing(k + 1, len(todo), a, b)
    return read_games(path)


def _pairing_task(names: tuple[str, str], k: int, config: TournamentConfig,
                  game_config: GameConfig) -> PairingResult:
    """One pairing of :func:`run_tournament` (in a Ray task): the same seeds as locally."""
    import asyncio

    from harness.policies import PolicyContext, resolve

    ctx = PolicyContext(config=game_config)
    pols = {n: resolve(n, ctx) for n in set(names)}
    return asyncio.run(play_pairing(pols[names[0]], pols[names[1]], config.games,
                                    seed=config.seed + 1000 * (k + 1),
                                    condition_seed=config.seed, conditions=config.conditions,
                                    config=game_config, id_prefix=f"p{k:03d}-", record=False))


def _play_on_ray(config: TournamentConfig, todo: list[tuple[str, str]],
                 done: set[tuple[str, str]], path: Path, game_config: GameConfig,
                 address: str | None,
                 on_pairing: Callable[[int, int, str, str], None] | None) -> None:
    """Every missing pairing as a Ray task; results appended in pairing order (a kill loses
    only the pairings not yet written, as locally)."""
    llm = [n for n in config.policies if n.startswith("llm:")]
    if llm:
        raise ValueError(f"--backend ray: LLM policies ({', '.join(llm)}) play locally only "
                         "(their provider limits, cache and cassettes live in one process)")
    from harness.openloop.raybackend import ray_init

    ray = ray_init(address)
    task = ray.remote(_pairing_task)
    futures = {k: task.remote(ab, k, config, game_config)
               for k, ab in enumerate(todo) if ab not in done}
    for k, (a, b) in enumerate(todo):
        if k in futures:
            _append(path, ray.get(futures.pop(k)))
        if on_pairing is not None:
            on_pairing(k + 1, len(todo), a, b)
