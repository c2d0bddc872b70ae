"""Method selection shared by the evaluation domains (real clips, held-out synthetic videos)."""

from __future__ import annotations

from collections.abc import Mapping

import dagster as dg

from pipeline.core.errors import SynthstabError
from pipeline.evaluation import runner
from pipeline.evaluation.weight_sources import WeightsChoice


def method_estimators(methods, *, smoothing: str) -> list[str]:
    """The motion estimator of each method of ``methods`` (default: all); an unknown name is a ``dg.Failure``."""
    try:
        return [runner.resolve_method(n, smoothing=smoothing).motion
                for n in (list(runner.METHODS) if methods is None else methods)]
    except SynthstabError as err:
        raise dg.Failure(str(err)) from None


def used_weights(specs: Mapping, weights: Mapping[str, WeightsChoice]) -> dict[str, WeightsChoice]:
    """The weight choices of the estimators that ``specs`` run (for the asset's metadata)."""
    return {s.motion: weights[s.motion] for s in specs.values() if s.motion in weights}


def runnable_methods(context, methods, *, smoothing: str, weights: Mapping[str, WeightsChoice]):
    """``(specs, skipped)``: the methods of ``methods`` (default: all of
    :data:`pipeline.evaluation.runner.METHODS`) that can run here, each skip logged; a
    ``dg.Failure`` when none can.

    ``weights`` maps each learned estimator to its weights
    (:func:`pipeline.defs.common.weights.choose_weights`); one whose requested source has none
    is skipped with that reason.
    """
    specs, skipped = {}, {}
    try:
        for name in (list(runner.METHODS) if methods is None else methods):
            spec = runner.resolve_method(name, smoothing=smoothing)
            choice = weights.get(spec.motion)
            reason = choice.error if choice is not None and choice.error else runner.unavailable_reason(
                spec, weights=choice.folder if choice is not None else None)
            if reason is None:
                specs[name] = spec
            else:
                skipped[name] = reason
    except SynthstabError as err:
        raise dg.Failure(str(err)) from None
    for name, why in skipped.items():
        context.log.warning(f"skipping {name}: {why}")
    if not specs:
        raise dg.Failure("none of the requested methods can run here")
    return specs, skipped


def run_and_score(context, key: str, condition: str, specs: dict, source, out_dir, *,
                  weights: Mapping[str, WeightsChoice], true_params=None, on_run=None) -> tuple[list[dict], dict]:
    """Every method of ``specs`` on ``source`` into ``out_dir``, then one scoring pass.

    Failures are logged and become invalid rows (they lower the success rate); ``on_run``
    is called with each successful :class:`~pipeline.evaluation.runner.MethodRun` (e.g. to
    write its recording). Each learned method loads the weights ``weights`` chose for its
    estimator.

    Returns
    -------
    rows : the score rows with ``clip``, ``condition``, ``motion`` and ``smoothing`` added.
    outputs : method name -> video, of the runs that succeeded (what the output checks read).
    """
    runs, outputs = [], {}
    for name, spec in specs.items():
        choice = weights.get(spec.motion)
        run = runner.run_method(name, spec, source, out_dir, weights=choice.folder if choice is not None else None)
        runs.append(run)
        if run.error:
            context.log.warning(f"{key} {name} failed: {run.error}")
            continue
        outputs[name] = run.video
        context.log.info(f"{key} {name}: stabilized in {run.seconds:.1f}s")
        if on_run is not None:
            on_run(run)
    # one scoring pass: the source's features are extracted once for every method
    rows = [{"clip": key, "condition": condition, **row,
             "motion": specs[row["method"]].motion, "smoothing": specs[row["method"]].smoothing,
             "fill": specs[row["method"]].fill}
            for row in runner.score_runs(source, runs, true_params=true_params)]
    return rows, outputs
