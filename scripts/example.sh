#!/usr/bin/env bash
# The main job on the bundled examples, from a fresh clone: set up; Spot -> stack, preview, dry-run
# print on the simulated ALPS printer; then a small MR volume -> backlit volume stack, preview.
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
.venv/bin/multilayer compute examples/emri/emri_small.dcm --layers 10 --tile acrylic-100mm \
  --resolution 512 --out out/emri
.venv/bin/multilayer preview out/emri --views "0,0;30,0;30,90"
echo "Layer images: out/spot/layer_*.png; views and contact sheet: out/spot/preview/; 3D preview: open out/spot/preview/stack.html in a browser"
echo "Dry-run print (simulated ALPS MD-5500): out/jobs/*/dry-run/ (tile_NN.png, assembled_*.png, assembled_sheet.png)"
echo "Volume stack: out/emri/layer_*.png (transmittance); backlit views beside the volume rendering: out/emri/preview/"
