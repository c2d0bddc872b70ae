#!/usr/bin/env bash
# Render the synthetic datasets of the active profile (SYNTHSTAB_PROFILE: tiny/default/paper)
# through Dagster: per video scene_recipes -> rendered_videos -> gt_xml -> gt_motion ->
# flow_cache_synthetic, two videos at a time; then the contact sheets.
# Usage: scripts/materialize_synthetic.sh [DATASET ...]   (default: all datasets)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
export DAGSTER_HOME=${DAGSTER_HOME:-$PWD/.dagster_home}
JOBS=${JOBS:-2}
mkdir -p "$DAGSTER_HOME"
datasets=("$@")
keys=$("$VENV/bin/python" -c "
import sys
from pipeline.silver import datasets as d
names = sys.argv[1:] or list(d.DATASET_CONDITIONS)
print(' '.join(k for n in names for k in d.dataset_keys(n)))" "${datasets[@]}")
echo "$keys" | tr ' ' '\n' | xargs -P "$JOBS" -I{} "$VENV/bin/dagster" asset materialize -m pipeline.definitions \
  --select scene_recipes,rendered_videos,gt_xml,gt_motion,flow_cache_synthetic --partition {} >/dev/null
"$VENV/bin/dagster" asset materialize -m pipeline.definitions --select synthetic_contact_sheets >/dev/null
echo "rendered: $keys"
