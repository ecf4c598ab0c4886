"""A closed-loop tournament's games in the viewer (``harness view TOURNAMENT_DIR``).

A tournament's ``games.csv`` holds one row per game (``ped, veh, game, ped_x0, veh_y0,
ped_v0, veh_v0, outcome, ped_score, veh_score, terminal_frame``) but not the players' inputs.
A game is shown by playing its **whole pairing again exactly as the tournament played it**:
the same policies, the same seeds (``seed + 1000 (k + 1)`` for the k-th pairing, the
tournament's ``seed`` for the initial conditions; :func:`harness.closedloop.tournament.
run_tournament`), the same batch. The replay's recorded inputs and states are then what the
page plays, and every game is checked against the row the tournament wrote (terminal frame,
outcome, both scores): ``identical`` says whether it matches. A pairing that cannot be
re-played (an LLM policy without its provider set-up) is shown from its initial state with
the reason, never as a recording.

Proxies (``proxy:``) and policies whose metadata says ``"synthetic": true`` are synthetic;
the view says so (:func:`harness.report.closedloop.synthetic_note`).
"""

from __future__ import annotations

import csv
import json
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from harness.game import ACTION_NAMES, DEFAULT_CONFIG
from harness.policies.registry import PolicyContext, resolve

PAGE_LIMIT = 200
_CACHE_PAIRINGS = 4


def _f(v: Any, nd: int = 2) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return round(x, nd) if np.isfinite(x) else None


class TournamentView:
    """A tournament directory opened for viewing (read-only)."""

    def __init__(self, path: str | Path, config=None) -> None:
        self.path, self.config = Path(path), config or DEFAULT_CONFIG
        with (self.path / "games.csv").open(newline="", encoding="utf-8") as fh:
            self.rows = [r for r in csv.DictReader(fh) if r.get("terminal_frame")]
        for r in self.rows:
            r["game_id"] = f"{r['ped']}|{r['veh']}|{r['game']}"
        self.index = {r["game_id"]: r for r in self.rows}
        self.name = f"tournament {self.path.name}"
        man = self.path / "manifest.json"
        self.tconfig: dict[str, Any] = {}
        if man.exists():
            try:
                self.tconfig = json.loads(man.read_text("utf-8")).get("config") or {}
            except json.JSONDecodeError:
                self.tconfig = {}
        names = sorted({r["ped"] for r in self.rows} | {r["veh"] for r in self.rows})
        self.synthetic_policies = self._synthetic(names)
        self.synthetic = bool(self.synthetic_policies)
        self._pairings: OrderedDict[tuple[str, str], Any] = OrderedDict()

    def _synthetic(self, names: list[str]) -> list[str]:
        from harness.report.closedloop import synthetic_note

        out = []
        for n in names:
            if n.startswith("proxy:"):
                out.append(n)
                continue
            try:
                pol = resolve(n, PolicyContext(config=self.config))
            except Exception:  # noqa: BLE001 - unresolvable here: not known to be synthetic
                continue
            if synthetic_note([pol]).startswith("SYNTHETIC"):
                out.append(n)
        return out

    @property
    def synthetic_note(self) -> str | None:
        """The page's label, or ``None`` when no policy here is synthetic."""
        if not self.synthetic_policies:
            return None
        return ("SYNTHETIC: " + ", ".join(self.synthetic_policies) + " built on synthetic data "
                "(simulated participants, or trained on them); these games describe the "
                "simulation, not people.")

    def __len__(self) -> int:
        return len(self.rows)

    def games(self, offset: int = 0, limit: int = PAGE_LIMIT) -> dict[str, Any]:
        """A page of the games."""
        offset = max(0, int(offset))
        page = self.rows[offset:offset + max(1, min(int(limit), 1000))]
        rows = [{"game_id": r["game_id"], "outcome": r["outcome"],
                 "ped_score": _f(r["ped_score"]), "veh_score": _f(r["veh_score"]),
                 "duration_s": _f(int(r["terminal_frame"]) * self.config.dt), "category": "",
                 "ped_player": r["ped"], "veh_player": r["veh"], "abandoned": False,
                 "synthetic": r["ped"] in self.synthetic_policies
                 or r["veh"] in self.synthetic_policies} for r in page]
        return {"name": self.name, "synthetic": self.synthetic, "note": self.synthetic_note,
                "total": len(self.rows), "offset": offset, "rows": rows}

    def _replay_pairing(self, ped: str, veh: str):
        """The pairing re-played as the tournament played it (cached)."""
        key = (ped, veh)
        if key in self._pairings:
            self._pairings.move_to_end(key)
            return self._pairings[key]
        from harness.closedloop.matches import play_pairing
        from harness.closedloop.tournament import TournamentConfig

        cfg = TournamentConfig(**self.tconfig)
        k = cfg.pairings().index(key)
        ctx = PolicyContext(config=self.config)
        pol_a = resolve(ped, ctx)
        pol_b = pol_a if ped == veh else resolve(veh, ctx)
        import asyncio
        from concurrent.futures import ThreadPoolExecutor

        coro = play_pairing(pol_a, pol_b, cfg.games, seed=cfg.seed + 1000 * (k + 1),
                            condition_seed=cfg.seed, conditions=cfg.conditions,
                            config=self.config, id_prefix=f"p{k:03d}-", record=True)
        with ThreadPoolExecutor(1) as ex:  # its own event loop, whatever thread calls
            res = ex.submit(asyncio.run, coro).result()
        self._pairings[key] = res
        while len(self._pairings) > _CACHE_PAIRINGS:
            self._pairings.popitem(last=False)
        return res

    def game(self, game_id: str) -> dict[str, Any]:
        """One game: states and inputs frame by frame, and whether they are the recording's.

        Raises:
            KeyError: unknown game id.
        """
        r = self.index.get(game_id)
        if r is None:
            raise KeyError(f"unknown game {game_id!r}")
        init = [float(r[k]) for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0")]
        base = {"game_id": game_id, "initial": init, "orientation": "horizontal",
                "outcome": r["outcome"], "ped_score": _f(r["ped_score"]),
                "veh_score": _f(r["veh_score"]),
                "meta": {"ped_player": r["ped"], "veh_player": r["veh"]},
                "synthetic": r["ped"] in self.synthetic_policies
                or r["veh"] in self.synthetic_policies}
        try:
            res = self._replay_pairing(r["ped"], r["veh"])
            i = list(res.game_id).index(r["game"]) if r["game"] in set(res.game_id) \
                else int(r["game"])
        except Exception as exc:  # noqa: BLE001 - shown on the page
            return {**base, "states": [[init[0], init[2], init[1], init[3]]],
                    "ped_action": ["hold"], "veh_action": ["hold"], "identical": False,
                    "note": f"cannot re-play this pairing here: {exc}"}
        ep = res.episode
        t = int(ep.terminal_frame[i])
        states = np.asarray(ep.states[i][:t + 1])
        pa = [ACTION_NAMES[int(a)] for a in ep.ped_actions[i][:t + 1]]
        va = [ACTION_NAMES[int(a)] for a in ep.veh_actions[i][:t + 1]]
        pa[-1] = va[-1] = "hold"  # the terminal frame's input is never applied
        same = (t == int(r["terminal_frame"]) and res.outcome_names[i] == r["outcome"]
                and abs(float(ep.ped_score[i]) - float(r["ped_score"])) < 1e-6
                and abs(float(ep.veh_score[i]) - float(r["veh_score"])) < 1e-6)
        note = None if same else (
            f"the re-played game ends {res.outcome_names[i]} at frame {t} "
            f"({float(ep.ped_score[i]):.2f} / {float(ep.veh_score[i]):.2f}); the tournament "
            f"recorded {r['outcome']} at frame {r['terminal_frame']}: this is not the recording")
        return {**base, "states": np.round(states, 6).tolist(), "ped_action": pa,
                "veh_action": va, "identical": same, "note": note}


__all__ = ["TournamentView"]
