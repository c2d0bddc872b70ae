"""FlowFitNet's numpy forward equals the torch network's, and its weights files are safe."""

import json

import numpy as np
import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation import flowfit_numpy as fnp
from pipeline.estimation import model as mdl
from pipeline.estimation.checkpoints import export_inference, save_checkpoint, CHECKPOINT_FORMAT, plain_values
from pipeline.estimation.model import FlowFitConfig, FlowFitNet


def random_net(seed=0, **kw):
    torch.manual_seed(seed)
    net = FlowFitNet(FlowFitConfig(input_size=32, **kw)).eval()
    with torch.no_grad():  # a non-trivial confidence head
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    return net


def weights_of(net):
    params = {k: v.detach().numpy().astype(np.float32) for k, v in net.state_dict().items()}
    from dataclasses import asdict

    return fnp.FlowFitWeights(plain_values(asdict(net.config)), params)


@pytest.mark.parametrize("iterations", [0, 1, 2])
def test_numpy_forward_equals_torch(iterations):
    net = random_net(iterations=iterations)
    rng = np.random.default_rng(iterations)
    x = np.concatenate([rng.uniform(0, 1, (2, 32, 56)), rng.normal(0, 0.3, (2, 32, 56))]).astype(np.float32)
    with torch.no_grad():
        t, w = net(torch.from_numpy(x)[None], return_weights=True)
    targets, conf = fnp.forward(weights_of(net), x)
    # torch runs in float32 and each IRLS step amplifies its rounding (which depends on the
    # CPU's kernels: 3e-5 on one machine after two steps); numpy runs in float64
    np.testing.assert_allclose(targets, t[0].numpy(), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(conf, w[0].numpy(), rtol=1e-4, atol=1e-5)
    assert fnp.HUBER_STEPS == mdl.HUBER_STEPS


def test_export_and_load_round_trip(tmp_path):
    net = random_net()
    from dataclasses import asdict

    save_checkpoint({"format": CHECKPOINT_FORMAT, "model": net.state_dict(), "head": "fit",
                     "model_config": plain_values(asdict(net.config)), "history": [], "epoch": 0}, tmp_path / "f.pt")
    path = export_inference(tmp_path / "f.pt", tmp_path / "f.npz")
    loaded = fnp.load_inference_weights(path)
    assert loaded.config == weights_of(net).config
    for k, v in weights_of(net).params.items():
        np.testing.assert_array_equal(loaded.params[k], v)


def test_hostile_weights_are_one_line_errors(tmp_path):
    good = weights_of(random_net())
    fnp.save_inference_weights(tmp_path / "ok.npz", good)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(SynthstabError, match="cannot read"):
        fnp.load_inference_weights(tmp_path / "junk.npz")

    def write(name, config=None, **params):
        meta = json.dumps({"format": fnp.INFERENCE_FORMAT, "config": config or good.config})
        np.savez(tmp_path / name, meta=np.array(meta), **{**good.params, **params})
        return tmp_path / name

    cases = {"iterations": dict(config={**good.config, "iterations": 10 ** 9}),
             "input_size": dict(config={**good.config, "input_size": 65536}),
             "channels": dict(config={**good.config, "channels": [8, 16, 16, 10 ** 6]})}
    for needle, kw in cases.items():
        with pytest.raises(SynthstabError, match=needle):
            fnp.load_inference_weights(write(f"{needle}.npz", **kw))
    bad = good.params["encoder.1.weight"].copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(SynthstabError, match="non-finite"):
        fnp.load_inference_weights(write("nan.npz", **{"encoder.1.weight": bad}))
    with pytest.raises(SynthstabError, match="float32 of shape"):
        fnp.load_inference_weights(write("shape.npz", **{"encoder.1.weight": bad[:1]}))
    obj = tmp_path / "pickle.npz"
    np.savez(obj, meta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(SynthstabError):
        fnp.load_inference_weights(obj)


def test_default_estimator_does_not_import_torch():
    import subprocess
    import sys

    code = ("import sys; from pipeline.estimation import make_estimator; e = make_estimator('learned'); "
            "import numpy as np; s = e.prepare(np.zeros((90, 160, 3), np.uint8)); e.estimate(s, s); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
