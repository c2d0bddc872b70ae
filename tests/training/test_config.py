

def test_schedule_defaults_to_the_profile_and_the_environment_picks_another(monkeypatch):
    import pytest

    from pipeline.training.config import SCHEDULES, schedule_name

    monkeypatch.delenv("SYNTHSTAB_SCHEDULE", raising=False)
    assert schedule_name("default") == "default"
    monkeypatch.setenv("SYNTHSTAB_SCHEDULE", "paper-cpu")
    assert schedule_name("paper") == "paper-cpu"
    assert set(SCHEDULES["paper-cpu"]) == {"tr", "rs", "all", "fit"}
    monkeypatch.setenv("SYNTHSTAB_SCHEDULE", "weekend")
    with pytest.raises(ValueError, match="unknown training schedule 'weekend'"):
        schedule_name("paper")


def test_paper_cpu_schedule_fits_its_budget():
    """~0.7 s per AffineNet step of 40 and ~3 ms per FlowFitNet pair (the numbers the
    schedule's comment gives): the eight checkpoints of the paper profile in under 2 h."""
    from pipeline.core import catalogue
    from pipeline.training.config import SCHEDULES

    sched = SCHEDULES["paper-cpu"]
    vsnc35, both = 35 * 400, 100 * 400  # pairs of the paper profile's datasets
    seconds = 0.0
    for spec in catalogue.CHECKPOINTS.values():
        cfg = sched[spec.head]
        pairs = min(vsnc35 if spec.datasets == ("vsnc35",) else both, cfg.max_pairs or both)
        per_pair = 0.003 * 2 if spec.head == "fit" else 0.7 / 40  # FlowFitNet mirrors its pairs
        seconds += cfg.epochs * pairs * (1 - cfg.val_fraction) * per_pair
    assert seconds < 2 * 3600, seconds / 3600


def test_a_checkpoint_config_names_its_schedule():
    from dataclasses import asdict

    from pipeline.training.config import SCHEDULES, schedule_of

    for name in ("default", "paper-cpu", "paper", "tiny"):
        cfg = asdict(SCHEDULES[name]["tr"])
        cfg["betas"] = list(cfg["betas"])   # as a checkpoint stores it
        cfg["device"] = "cuda"              # the device does not matter
        assert schedule_of("tr", cfg) == name
    assert schedule_of("tr", {**asdict(SCHEDULES["default"]["tr"]), "epochs": 7}) is None
    assert schedule_of("nonsense", asdict(SCHEDULES["default"]["tr"])) is None
