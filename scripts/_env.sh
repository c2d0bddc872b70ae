# Sourced by the materialize scripts: the repo root, the venv, DAGSTER_HOME and the dagster command.
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV=${VENV:-.venv}
export DAGSTER_HOME=${DAGSTER_HOME:-$PWD/.dagster_home}
mkdir -p "$DAGSTER_HOME"
# An empty instance config: Dagster's defaults, without its "no dagster.yaml found" warning per run.
[ -e "$DAGSTER_HOME/dagster.yaml" ] || : >"$DAGSTER_HOME/dagster.yaml"
PY="$VENV/bin/python"
dagster=("$VENV/bin/dagster" asset materialize -m pipeline.definitions)
