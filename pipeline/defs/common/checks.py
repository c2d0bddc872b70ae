"""Asset checks over :mod:`pipeline.evaluation.checks`: Dagster's side only (specs, results).

Stabilized outputs are checked inside their (partitioned) asset, which knows the input and
the methods that ran, and returns the results with its materialization (Dagster checks are
per asset, not per partition, so a separate check could not tell which clip to look at).
Checkpoints get a standalone check (:func:`checkpoint_check`): it runs with the checkpoint's
materialization and also on its own (the UI's "Execute" on the check, or ``dg.materialize``
with ``selection=dg.AssetSelection.checks(...)``), e.g. after a checkpoint was trained by a
script outside Dagster into the storage root.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import dagster as dg

from pipeline.core import catalogue
from pipeline.defs.common.resources import StorageRoot
from pipeline.evaluation import checks

_SEVERITY = {checks.ERROR: dg.AssetCheckSeverity.ERROR, checks.WARN: dg.AssetCheckSeverity.WARN}


def _metadata(outcome: checks.Outcome) -> dict:
    out = {"message": dg.MetadataValue.text(outcome.message)}
    for key, value in outcome.metadata.items():
        if isinstance(value, (dict, list, tuple)):
            out[key] = dg.MetadataValue.json(value)
        elif value is not None:
            out[key] = value
    return out


def check_result(outcome: checks.Outcome, asset_key: dg.AssetKey | None = None) -> dg.AssetCheckResult:
    """One pure :class:`~pipeline.evaluation.checks.Outcome` as a Dagster check result."""
    return dg.AssetCheckResult(check_name=outcome.name, passed=bool(outcome.passed), asset_key=asset_key,
                               severity=_SEVERITY[outcome.severity], metadata=_metadata(outcome),
                               description=outcome.message)


def output_check_specs(asset: str) -> list[dg.AssetCheckSpec]:
    """The stabilized-output checks of ``asset`` (results come with its materialization)."""
    return [dg.AssetCheckSpec(name, asset=asset, description=text) for name, text in checks.OUTPUT_CHECKS.items()]


def output_check_results(source, outputs: Mapping[str, object], specs: Mapping[str, catalogue.Method]
                         ) -> list[dg.AssetCheckResult]:
    """The output checks of every successful method run (``outputs``: name -> video) against
    ``source``; external baselines' borders are reported, not failed (they show them by design)."""
    exempt: Iterable[str] = [n for n in outputs if specs[n].external]
    return [check_result(o) for o in checks.check_outputs(source, outputs, border_exempt=exempt)]


def checkpoint_check(spec: catalogue.Checkpoint, checkpoint_path) -> dg.AssetChecksDefinition:
    """Finite weights, config in bounds and validation error of checkpoint asset ``spec.name``
    (``checkpoint_path(storage)`` gives its file); the validation bound is a warning."""
    key = dg.AssetKey(spec.name)

    @dg.multi_asset_check(
        name=f"{spec.name}_checks",
        specs=[dg.AssetCheckSpec(name, asset=key, description=text) for name, text in checks.CHECKPOINT_CHECKS.items()],
        description=f"Quality of checkpoint {spec.name}: {'; '.join(checks.CHECKPOINT_CHECKS.values())}.")
    def _checks(storage: StorageRoot):
        for outcome in checks.check_checkpoint(spec, checkpoint_path(storage)):
            yield check_result(outcome, key)

    return _checks
