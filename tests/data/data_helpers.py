"""Helpers for the data-stage tests: a tiny hand-written data directory."""

from __future__ import annotations

from pathlib import Path

GAMES = """game_id,ped_x0,veh_y0,ped_v0,veh_v0,position_condition,note
a,-15.0,-30.0,1.5,3.0,balanced,first
b,-14.0,-32.0,1.8,2.4,pedestrian-advantaged,second
"""

FRAMES = """game_id,frame,ped_action,veh_action
a,0,hold,hold
a,1,acc,hold
a,2,hold,dec
b,0,hold,hold
b,1,hold,acc
"""


def write_dir(path: Path, games: str = GAMES, frames: str = FRAMES,
              info: str | None = None) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "games.csv").write_text(games)
    (path / "frames.csv").write_text(frames)
    if info is not None:
        (path / "dataset.json").write_text(info)
    return path
