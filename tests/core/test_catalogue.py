"""The method catalogue: every registry derives from it, and it is consistent."""

import pytest

from pipeline.core import catalogue


def test_every_reference_resolves():
    for est in catalogue.ESTIMATORS.values():
        assert all(c in catalogue.CHECKPOINTS for c in est.checkpoints)
    for m in catalogue.METHODS.values():
        if not m.external:
            assert m.motion in catalogue.ESTIMATORS and m.smoothing in catalogue.SMOOTHERS
    assert catalogue.DEFAULT_ESTIMATOR in catalogue.ESTIMATORS
    assert catalogue.DEFAULT_SMOOTHER in catalogue.SMOOTHERS


def test_registries_are_derived_from_the_catalogue():
    from pipeline.estimation import factory
    from pipeline.evaluation import runner
    from pipeline.stabilizer import smoothing

    assert list(smoothing.SMOOTHERS) == list(catalogue.SMOOTHERS)
    assert set(factory.ESTIMATORS) == set(catalogue.ESTIMATORS)
    assert set(factory.LEARNED_VARIANTS) == {n for n, e in catalogue.ESTIMATORS.items() if e.learned}
    assert factory.LEARNED_VARIANTS["learned-paper"] == ("f_tr.pt", "f_rs.pt")
    assert runner.METHODS is catalogue.METHODS


def test_labels_and_ablation_order():
    assert catalogue.label("more-data") == catalogue.label("learned-vsac65") == "more data (VSNC35 + VSAC65)"
    assert "FlowFitNet motion" in catalogue.label("l1-smoothing")
    assert catalogue.label("zz-unknown") == "zz-unknown"
    order = catalogue.ablation_order()
    assert order.index("paper") < order.index("learned-paper") and "klt" not in order


def test_duplicate_names_are_refused():
    with pytest.raises(ValueError, match="declared twice"):
        catalogue._index([catalogue.Smoother("a", ""), catalogue.Smoother("a", "")])


def test_unknown_estimator_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown motion estimator 'nope'.*klt"):
        catalogue.estimator("nope")


def test_command_line_lists_names(capsys):
    assert catalogue.main(["checkpoints"]) == 0
    assert capsys.readouterr().out.strip().split(",") == [*catalogue.CHECKPOINTS, catalogue.FLOW_CHECKPOINT]
    assert catalogue.main(["bogus"]) == 2
