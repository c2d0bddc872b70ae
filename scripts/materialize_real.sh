#!/usr/bin/env bash
# Materialize real_videos, every stabilized_videos partition, then metric_tables.
# Partitioned and unpartitioned assets need separate CLI calls (ENV.md).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
export DAGSTER_HOME=${DAGSTER_HOME:-$PWD/.dagster_home}
mkdir -p "$DAGSTER_HOME"
dagster=("$VENV/bin/dagster" asset materialize -m pipeline.definitions)
"${dagster[@]}" --select real_videos
for key in $("$VENV/bin/python" -c "from pipeline import clips; print(' '.join(c.key for c in clips.list_clips()))"); do
  "${dagster[@]}" --select stabilized_videos --partition "$key"
done
"${dagster[@]}" --select metric_tables
"$VENV/bin/python" -c "
import json; from pipeline import tables; from pipeline.storage import default_storage_root
rows = json.loads((default_storage_root() / 'metrics' / 'real_summary.json').read_text())
print(tables.markdown_table(rows, ['method', 'condition', 'videos', 'success_rate', 'stability', 'residual_shake_px', 'distortion', 'cropping']))"
