"""Evaluation: the field's metrics, the vid.stab baseline, benchmarks, fuzzing and the
end-to-end yardstick (pure; the Dagster assets in ``pipeline.defs.evaluation`` call these).
"""
