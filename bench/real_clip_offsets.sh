#!/usr/bin/env bash
# Frame offsets of the real Pose2Sim clip, estimated from BlazePose detections (writes bench/results/real_clip_offsets.json).
set -euo pipefail
cd "$(dirname "$0")/.."
V=../shared/data/video/pose2sim_single
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
.venv/bin/mvpose convert video --calibration mvpose_ros/data/rigs/pose2sim_single.yaml \
  --videos $V/cam01.mp4 $V/cam02.mp4 $V/cam03.mp4 $V/cam04.mp4 --out "$work/bag" 2>/dev/null
.venv/bin/mvpose detect "$work/bag" --out "$work/det.npz" --estimate-offsets 6 --json 2>/dev/null \
  | .venv/bin/python -c "import json, sys; sys.path.insert(0, 'bench'); from _common import write_result; \
from pathlib import Path; write_result(Path('bench/results/real_clip_offsets.json'), \
{'benchmark': 'real_clip_offsets', 'command': 'bench/real_clip_offsets.sh', **json.loads(sys.stdin.read())})"
cat bench/results/real_clip_offsets.json
