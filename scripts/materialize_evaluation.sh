#!/usr/bin/env bash
# The evaluation and the report on the active profile (SYNTHSTAB_PROFILE, default: default):
# every evaluated method on each held-out synthetic video (synthetic_stabilized, needs the
# adverse_test videos: scripts/materialize_synthetic.sh adverse_test), the synthetic metric
# tables, the affine accuracy of paper Table 5 (affine_accuracy; AFFINE=0 keeps the last one,
# e.g. from `synthstab affine-benchmark --json-out data/metrics/affine_accuracy.json`), then the
# report HTML.
# Real clips are evaluated by scripts/materialize_real.sh (make demo / SYNTHSTAB_REAL_VIDEOS).
# EVERY=N evaluates every N-th held-out video of each condition only (the tables say how many videos they
# average); METHODS=ours,paper,klt,... runs those methods only (default: every available one),
# and with KEEP=1 keeps each video's rows of the other methods from the last run.
set -euo pipefail
source "$(dirname "$0")/_env.sh"
if ! [[ "${EVERY:-1}" =~ ^[1-9][0-9]*$ ]]; then echo "EVERY must be a positive integer, got '${EVERY}'" >&2; exit 2; fi
config=()
if [ -n "${METHODS:-}" ]; then
  cfg=$(mktemp --suffix=.yaml)
  trap 'rm -f "$cfg"' EXIT
  printf 'ops:\n  synthetic_stabilized:\n    config:\n      methods: [%s]\n      keep_other_methods: %s\n' \
    "$METHODS" "$([ "${KEEP:-0}" = 1 ] && echo true || echo false)" >"$cfg"
  config=(-c "$cfg")
fi
keys=$("$PY" -c "
import sys
from pipeline.silver import datasets as d
print(' '.join(d.every_nth_per_condition('adverse_test', int(sys.argv[1]))))" "${EVERY:-1}")
n=$(wc -w <<<"$keys")
i=0
for key in $keys; do
  i=$((i + 1))
  echo "[$i/$n] synthetic_stabilized $key" >&2
  "${dagster[@]}" --select synthetic_stabilized --partition "$key" "${config[@]}" >/dev/null
done
"${dagster[@]}" --select synthetic_metric_tables >/dev/null
if [ "${AFFINE:-1}" != 0 ]; then "${dagster[@]}" --select affine_accuracy >/dev/null; fi
"${dagster[@]}" --select report >/dev/null
echo "report: $("$PY" -c "from pipeline.core.layout import Layout; print(Layout.at().report_html)")"
