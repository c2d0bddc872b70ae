"""The learned motion estimator: flow caches of the synthetic videos, then f_tr and f_rs.

Checkpoints are written under the storage root (``models/<profile>/``) and resume from
their last epoch; ``make ship-weights`` copies the default profile's into ``assets/models``.
"""

import time

import dagster as dg
import numpy as np

from ... import flow_cache, training
from ...model import ModelConfig
from ...silver import datasets, generate
from ..resources import StorageRoot, png_md
from ..synthetic.assets import load_recipe, video_partitions

TRAIN_DATASET = "vsnc35"  # the paper trains on VSNC35Synth only


class TrainingConfig(dg.Config):
    dataset: str = TRAIN_DATASET
    resume: bool = True


def build_learning_assets(profile: datasets.Profile | None = None):
    profile = profile or datasets.active_profile()
    partitions = video_partitions(profile)

    def video_dir(storage: StorageRoot, key: str):
        return storage.synthetic_video(profile.name, key)

    @dg.asset(group_name="learning", partitions_def=partitions, deps=["rendered_videos", "gt_motion"],
              description="Network images + DIS optical flow (float16) of one synthetic video, with its GT motion.")
    def flow_cache_synthetic(context: dg.AssetExecutionContext, storage: StorageRoot) -> dg.MaterializeResult:
        key = context.partition_key
        vdir = video_dir(storage, key)
        recipe = load_recipe(storage, profile, key)
        with np.load(vdir / "gt_motion.npz") as gt:
            params = gt["params"]
        frames = generate.first_frames(vdir / "frames.mp4", recipe.n_frames)
        t0 = time.perf_counter()
        summary = flow_cache.build_flow_cache(frames, params, vdir / "flow_cache", name=key)
        # Score the flow estimator against the renderer's exact flow on a few pairs.
        cam = generate.load_camera(vdir)
        depth = generate.load_depth(vdir)
        flows = np.load(vdir / "flow_cache" / "flows.npy", mmap_mode="r")
        epes = []
        for i in np.linspace(0, len(flows) - 1, min(8, len(flows))).astype(int):
            exact = flow_cache.exact_network_flow(depth[i], cam["poses"][i], cam["poses"][i + 1], cam["K"])
            epes.append(float(np.nanmean(np.hypot(*(flows[i].astype(np.float32) - exact)))))
        return dg.MaterializeResult(metadata={**summary, "seconds": round(time.perf_counter() - t0, 2),
                                              "epe_vs_exact_px": float(np.mean(epes)) if epes else None})

    def train(context, head: str, config: TrainingConfig, storage: StorageRoot, *, use_flow: bool = True):
        keys = datasets.dataset_keys(config.dataset, profile)
        dirs = [video_dir(storage, k) / "flow_cache" for k in keys]
        missing = [k for k, d in zip(keys, dirs) if not (d / "params.npy").is_file()]
        if missing:
            raise dg.Failure(f"flow caches missing for {', '.join(missing)}: materialize flow_cache_synthetic first")
        dataset = training.PairDataset(dirs, use_flow=use_flow)
        train_cfg = training.PROFILES[profile.name][head]
        name = {"tr": "f_tr", "rs": "f_rs", "all": "f_single"}[head] + ("" if use_flow else "_noflow")
        if config.dataset != TRAIN_DATASET:
            name += f"_{config.dataset}"
        ckpt = storage.path("models", profile.name, f"{name}.pt")
        model_config = ModelConfig(in_channels=4 if use_flow else 2, out_features=4 if head == "all" else 2)
        t0 = time.perf_counter()
        result = training.train_head(head, dataset, train_cfg, model_config=model_config, checkpoint_path=ckpt,
                                     data={"dataset": config.dataset, "profile": profile.name, "videos": keys},
                                     resume=config.resume, progress=False)
        png = training.plot_history(result.history, title=name)
        last = result.history[-1] if result.history else {}
        return dg.MaterializeResult(metadata={
            "checkpoint": dg.MetadataValue.path(str(ckpt)), "pairs": len(dataset), "epochs": len(result.history),
            "final_train_loss": last.get("train_loss"), "final_val_loss": last.get("val_loss"),
            "seconds": round(time.perf_counter() - t0, 1),
            "loss_curve": png_md(png, name)})

    @dg.asset(group_name="learning", deps=[flow_cache_synthetic],
              description="f_tr: translation network (tx, ty), trained on VSNC35Synth-like data only.")
    def f_tr(context: dg.AssetExecutionContext, config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
        return train(context, "tr", config, storage)

    @dg.asset(group_name="learning", deps=[flow_cache_synthetic],
              description="f_rs: rotation + scale network (theta, s), same architecture, separate weights.")
    def f_rs(context: dg.AssetExecutionContext, config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
        return train(context, "rs", config, storage)

    return [flow_cache_synthetic, f_tr, f_rs]
