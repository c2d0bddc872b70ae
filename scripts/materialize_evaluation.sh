#!/usr/bin/env bash
# The evaluation and the report on the active profile (SYNTHSTAB_PROFILE, default: default):
# every evaluated method on each held-out synthetic video (synthetic_stabilized, needs the
# adverse_test videos: scripts/materialize_synthetic.sh adverse_test), the synthetic metric
# tables, the affine accuracy of paper Table 5 (affine_accuracy; AFFINE=0 keeps the last one,
# e.g. from `synthstab affine-benchmark --json-out data/metrics/affine_accuracy.json`), then the
# report HTML.
# Real clips are evaluated by scripts/materialize_real.sh (make demo / SYNTHSTAB_REAL_VIDEOS).
set -euo pipefail
source "$(dirname "$0")/_env.sh"
for key in $("$PY" -c "from pipeline.silver import datasets as d; print(' '.join(d.dataset_keys('adverse_test')))"); do
  "${dagster[@]}" --select synthetic_stabilized --partition "$key" >/dev/null
done
"${dagster[@]}" --select synthetic_metric_tables >/dev/null
if [ "${AFFINE:-1}" != 0 ]; then "${dagster[@]}" --select affine_accuracy >/dev/null; fi
"${dagster[@]}" --select report >/dev/null
echo "report: $("$PY" -c "from pipeline.core.layout import Layout; print(Layout.at().reports / 'report.html')")"
