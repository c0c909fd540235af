#!/usr/bin/env bash
# The main job on the bundled example (Spot), from a fresh clone: set up, compute, preview.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/multilayer ]; then
  python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q .
fi
.venv/bin/multilayer compute examples/spot/spot_triangulated.obj --view +x --layers 9 \
  --tile borosilicate-4in --out out/spot
.venv/bin/multilayer preview out/spot
.venv/bin/multilayer print out/spot --printer alps-md5500 --dry-run --yes --jobs-dir out/jobs
echo "Layer images: out/spot/layer_*.png; views and contact sheet: out/spot/preview/"
echo "Dry-run print (simulated ALPS MD-5500): out/jobs/*/dry-run/ (tile_NN.png, assembled_*.png, assembled_sheet.png)"
