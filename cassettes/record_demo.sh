#!/usr/bin/env bash
# Re-record the shipped demo runs through the real provider path (litellm -> httpx -> the local
# OpenAI-compatible fake server):
#   1. open loop: two mock models x the four paper strategies x 48 keyframes;
#   2. closed loop: a small tournament of two mock-model LLM policies and the neutral robot
#      (4 games per ordered pairing, the nine Table S3 conditions).
# Writes cassettes/mock-assertive.jsonl.gz, cassettes/mock-cautious.jsonl.gz (gzip JSON Lines)
# and cassettes/demo/ (the 48 keyframes and the games they come from, so the replay needs no
# generated data; the closed-loop tournament's games.csv, the reference of its replay test).
#
#   bash cassettes/record_demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
export HARNESS_RUNS_DIR="$work/runs" HARNESS_CACHE_DIR="$work/cache" HARNESS_DATA_DIR="$work/data"
python -m harness.testing.fake_server --port 18765 --latency 0 & server=$!
trap 'kill $server 2>/dev/null || true; rm -rf "$work"' EXIT
for _ in $(seq 50); do python - <<'PY' && break || sleep 0.2
import httpx; httpx.get("http://127.0.0.1:18765/v1/models", timeout=0.5)
PY
done
rm -f cassettes/mock-assertive.jsonl cassettes/mock-cautious.jsonl \
      cassettes/mock-assertive.jsonl.gz cassettes/mock-cautious.jsonl.gz
python -m harness.cli run --models 'mock-*' --strategies paper --keyframes 48 \
    --references none --cassettes cassettes --record-mode all --no-cache \
    --run-dir "$work/runs/record" --quiet
python - "$work/runs/record" <<'PY'
import sys
from pathlib import Path

from harness.data.io import load_dataset, write_dataset
from harness.data.keyframes import read_keyframes, sample_keyframes, write_keyframes
from harness.openloop.session import default_data_path

ds = load_dataset(default_data_path())
kfs = sample_keyframes(ds, 48, 0)
games = sorted({k.game_id for k in kfs})
sub = ds.subset([ds.index_of(g) for g in games])
sub.name = ds.name + " (the games of the demo keyframes)"
out = Path("cassettes/demo")
write_dataset(sub, out / "data", info={"note": "subset of the default synthetic population "
                                      "(seed 0): the games of the 48 demo keyframes"})
write_keyframes(kfs, out / "keyframes.csv")
print(f"wrote {out}: {len(games)} games, {len(kfs)} keyframes")
PY
python -m harness.cli tournament llm:mock-cautious/hsn llm:mock-assertive/base robot-neutral \
    --games 4 --conditions paper --cassettes cassettes --record-mode all \
    --out "$work/runs/closedloop" --quiet
mkdir -p cassettes/demo/closedloop
cp "$work/runs/closedloop/games.csv" cassettes/demo/closedloop/games.csv
echo "wrote cassettes/demo/closedloop/games.csv"

