"""The learned motion estimators: flow caches of the synthetic videos, then every network of
:data:`MODEL_SPECS` (the paper's f_tr and f_rs, its ablations, and FlowFitNet).

Checkpoints are written under the storage root (``models/<profile>/``) and resume from
their last epoch; ``make ship-weights`` copies the default profile's into ``assets/models``.
"""

import time
from dataclasses import dataclass

import dagster as dg
import numpy as np

from ... import flow_cache, training
from ...model import ModelConfig
from ...silver import datasets, generate
from ..resources import StorageRoot, png_md
from ..synthetic.assets import load_recipe, video_partitions

class TrainingConfig(dg.Config):
    resume: bool = True


CROP_CACHE, FULL_FRAME_CACHE = "flow_cache", "flow_cache_full"


@dataclass(frozen=True)
class ModelSpec:
    """One trained network: its head, its training datasets, whether it sees the flow."""

    head: str
    datasets: tuple[str, ...]
    use_flow: bool = True
    description: str = ""

    @property
    def cache(self) -> str:
        """Flow-cache folder it trains on: FlowFitNet sees the full frame, the paper's networks a crop."""
        return FULL_FRAME_CACHE if self.head == "fit" else CROP_CACHE


#: Every checkpoint the pipeline trains (asset name = file name ``<name>.pt``); the learned
#: estimators of :data:`pipeline.estimators.LEARNED_VARIANTS` are built from these files.
MODEL_SPECS: dict[str, ModelSpec] = {
    "f_tr": ModelSpec("tr", ("vsnc35",), description="the paper's f_tr (tx, ty), trained on VSNC35Synth-like data"),
    "f_rs": ModelSpec("rs", ("vsnc35",), description="the paper's f_rs (theta, s): same architecture, own weights"),
    "f_single": ModelSpec("all", ("vsnc35",), description="ablation: one network for all four outputs"),
    "f_tr_noflow": ModelSpec("tr", ("vsnc35",), use_flow=False, description="ablation: f_tr without optical flow"),
    "f_rs_noflow": ModelSpec("rs", ("vsnc35",), use_flow=False, description="ablation: f_rs without optical flow"),
    "f_tr_vsac65": ModelSpec("tr", ("vsnc35", "vsac65"), description="ablation: f_tr with more data (+ VSAC65)"),
    "f_rs_vsac65": ModelSpec("rs", ("vsnc35", "vsac65"), description="ablation: f_rs with more data (+ VSAC65)"),
    "f_fit": ModelSpec("fit", ("vsnc35", "vsac65"),
                       description="FlowFitNet (beyond the paper): learned confidences + weighted LS fit of the flow, "
                                   "trained on VSNC35 + VSAC65 (all weathers)"),
}


def build_learning_assets(profile: datasets.Profile | None = None):
    profile = profile or datasets.active_profile()
    partitions = video_partitions(profile)

    def video_dir(storage: StorageRoot, key: str):
        return storage.synthetic_video(profile.name, key)

    @dg.asset(group_name="learning", partitions_def=partitions, deps=["rendered_videos", "gt_motion"],
              description="Network images + DIS optical flow (float16) of one synthetic video, with its GT motion: "
                          "256x256 centre crops (the paper's networks) and full frames (FlowFitNet).")
    def flow_cache_synthetic(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        vdir = video_dir(storage, key)
        recipe = load_recipe(storage, profile, key)
        with np.load(vdir / "gt_motion.npz") as gt:
            params = gt["params"]
        frames = generate.first_frames(vdir / "frames.mp4", recipe.n_frames)
        t0 = time.perf_counter()
        summary = flow_cache.build_flow_cache(frames, params, vdir / CROP_CACHE, name=key)
        full = flow_cache.build_flow_cache(frames, params, vdir / FULL_FRAME_CACHE, full_frame=True, name=key)
        summary["bytes"] += full["bytes"]
        # Score the flow estimator against the renderer's exact flow on a few pairs.
        cam = generate.load_camera(vdir)
        depth = generate.load_depth(vdir)
        flows = np.load(vdir / CROP_CACHE / "flows.npy", mmap_mode="r")
        epes = []
        for i in np.linspace(0, len(flows) - 1, min(8, len(flows))).astype(int):
            exact = flow_cache.exact_network_flow(depth[i], cam["poses"][i], cam["poses"][i + 1], cam["K"])
            epes.append(float(np.nanmean(np.hypot(*(flows[i].astype(np.float32) - exact)))))
        return dg.MaterializeResult(metadata={**summary, "seconds": round(time.perf_counter() - t0, 2),
                                              "epe_vs_exact_px": float(np.mean(epes)) if epes else None})

    def train(name: str, spec: ModelSpec, config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
        keys = [k for d in spec.datasets for k in datasets.dataset_keys(d, profile)]
        dirs = [video_dir(storage, k) / spec.cache for k in keys]
        missing = [k for k, d in zip(keys, dirs) if not (d / "params.npy").is_file()]
        if missing:
            raise dg.Failure(f"flow caches missing for {', '.join(missing)}: materialize flow_cache_synthetic first")
        dataset = training.PairDataset(dirs, use_flow=spec.use_flow)
        train_cfg = training.PROFILES[profile.name][spec.head]
        ckpt = storage.path("models", profile.name, f"{name}.pt")
        model_config = None if spec.head == "fit" else ModelConfig(
            in_channels=4 if spec.use_flow else 2, out_features=4 if spec.head == "all" else 2)
        t0 = time.perf_counter()
        result = training.train_head(spec.head, dataset, train_cfg, model_config=model_config, checkpoint_path=ckpt,
                                     data={"datasets": list(spec.datasets), "profile": profile.name, "videos": keys},
                                     resume=config.resume, progress=False)
        png = training.plot_history(result.history, title=name)
        last = result.history[-1] if result.history else {}
        return dg.MaterializeResult(metadata={
            "checkpoint": dg.MetadataValue.path(str(ckpt)), "head": spec.head, "datasets": ", ".join(spec.datasets),
            "pairs": len(dataset), "epochs": len(result.history),
            "final_train_loss": last.get("train_loss"), "final_val_loss": last.get("val_loss"),
            "seconds": round(time.perf_counter() - t0, 1),
            "loss_curve": png_md(png, name)})

    def model_asset(name: str, spec: ModelSpec) -> dg.AssetsDefinition:
        @dg.asset(name=name, group_name="learning", deps=[flow_cache_synthetic], description=spec.description)
        def _model(config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
            return train(name, spec, config, storage)

        return _model

    return [flow_cache_synthetic, *(model_asset(name, spec) for name, spec in MODEL_SPECS.items())]
