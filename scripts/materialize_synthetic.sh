#!/usr/bin/env bash
# Render the synthetic datasets of the active profile (SYNTHSTAB_PROFILE: tiny/default/paper)
# through Dagster: per video scene_recipes -> rendered_videos -> gt_xml -> gt_motion ->
# flow_cache_synthetic, two videos at a time (JOBS); then the contact sheets.
# Usage: scripts/materialize_synthetic.sh [DATASET ...]   (default: all datasets)
set -euo pipefail
source "$(dirname "$0")/_env.sh"
JOBS=${JOBS:-2}
datasets=("$@")
# Resumable: a video whose two flow caches are already written is skipped (FORCE=1 redoes all).
keys=$("$PY" -c "
import sys
from pipeline.core.layout import FlowCache, Layout
from pipeline.silver import datasets as d
force, names = sys.argv[1] == '1', sys.argv[2:] or list(d.DATASET_CONDITIONS)
profile = d.active_profile()
layout = Layout.at()
def done(key):
    v = layout.synthetic_video(profile.name, key)
    return all(FlowCache(v.flow_cache(full_frame=f)).params.is_file() for f in (False, True))
keys = [k for n in names for k in d.dataset_keys(n)]
todo = keys if force else [k for k in keys if not done(k)]
print(f'{len(keys) - len(todo)} of {len(keys)} videos already done', file=sys.stderr)
print(' '.join(todo))" "${FORCE:-0}" "${datasets[@]}")
# One Dagster run per video, in JOBS long-lived worker processes: a fresh
# 'dagster asset materialize' per video would re-import the code location each time
# (about 6 CPU s, as much as rendering 80 frames).
# shellcheck disable=SC2086  (the keys are words)
"$PY" -m pipeline.batch --jobs "$JOBS" $keys
# Dagster's run log only when the step fails (it is a few hundred DEBUG lines otherwise).
if ! log=$("${dagster[@]}" --select synthetic_contact_sheets 2>&1); then
    echo "$log" | tail -n 30 >&2
    echo "synthstab: the contact sheets failed" >&2
    exit 1
fi
echo "rendered: $keys"
