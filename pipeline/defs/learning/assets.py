"""The learned motion estimators: flow caches of the synthetic videos, then one asset per
checkpoint of :data:`pipeline.core.catalogue.CHECKPOINTS` (the paper's f_tr and f_rs, its
ablations, and FlowFitNet), each with its checks (finite weights, configuration, validation
error against the model card), the flow network ``f_flow`` (SilverFlow, trained on the
training videos' exact flow, checked against DIS on the held-out ones), and
``shipped_weights`` (``assets/models``, external).

Checkpoints are written under the storage root (``models/<profile>/``) and resume from
their last epoch. Each depends on the flow caches of its own training datasets only (never
the held-out ``adverse_test`` videos). The stabilization and evaluation assets read them
from there once finished (else the shipped weights; ``make ship-weights`` copies the
default profile's into ``assets/models``).
"""

import time

import dagster as dg
import numpy as np

from pipeline import training
from pipeline.core import catalogue
from pipeline.core.layout import FlowCache
from pipeline.defs.common.checks import check_result, checkpoint_check
from pipeline.defs.common.resources import StorageRoot, png_md
from pipeline.defs.common.synthetic import load_recipe, partitions_of, video_partitions
from pipeline.defs.common.weights import shipped_weights_asset
from pipeline.estimation.checkpoints import export_inference
from pipeline.estimation.model import ModelConfig
from pipeline.evaluation.weight_sources import sha256_prefix
from pipeline.silver import datasets, generate
from pipeline.silver.exact_flow import exact_static_flow


class TrainingConfig(dg.Config):
    resume: bool = True


class FlowCacheConfig(dg.Config):
    """The flow method of the paper networks' crop cache (a name of
    ``estimation.dense_flow.FLOW_METHODS``: ``dis`` by default, ``silverflow`` the learned
    flow); FlowFitNet's full-frame cache always holds the flow the default estimator fits."""

    flow_method: str = "dis"


#: SilverFlow's checkpoint (``models/<profile>/f_flow.pt``; shipped as ``assets/models/f_flow.pt``).
FLOW_CHECKPOINT = catalogue.FLOW_CHECKPOINT
#: The data sets SilverFlow trains on (the held-out ``adverse_test`` never).
FLOW_TRAINING_DATASETS = ("vsnc35", "vsac65")


def _cache_epe(files) -> float | None:
    """Mean EPE (network-crop px) of a video's cached crop flow against the renderer's exact
    static flow, on up to 8 pairs spread over the video."""
    cam = generate.load_camera(files.folder)
    depth = generate.load_depth(files.folder)
    flows = np.load(FlowCache(files.flow_cache()).flows, mmap_mode="r")
    epes = []
    for i in np.linspace(0, len(flows) - 1, min(8, len(flows))).astype(int):
        exact = training.flow_on_network_crop(exact_static_flow(depth[i], cam["poses"][i], cam["poses"][i + 1],
                                                                cam["K"]))
        epes.append(float(np.nanmean(np.hypot(*(flows[i].astype(np.float32) - exact)))))
    return float(np.mean(epes)) if epes else None


def build_learning_assets(profile: datasets.Profile | None = None):
    profile = profile or datasets.active_profile()
    partitions = video_partitions(profile)

    def video(storage: StorageRoot, key: str):
        return storage.layout().synthetic_video(profile.name, key)

    @dg.asset(group_name="learning", partitions_def=partitions, deps=["rendered_videos", "gt_motion"],
              description="Network images + optical flow (float16; DIS unless configured) of one synthetic video, "
                          "with its GT motion: 256x256 centre crops (the paper's networks) and 96-px full frames "
                          "with decluttered flow (FlowFitNet); the crop flow's EPE against the exact flow.")
    def flow_cache_synthetic(context: dg.AssetExecutionContext, config: FlowCacheConfig,
                             storage: StorageRoot) -> dg.MaterializeResult:
        from pipeline.estimation.dense_flow import FLOW_METHODS

        if config.flow_method not in FLOW_METHODS:
            raise dg.Failure(f"unknown flow method {config.flow_method!r}; choose one of {', '.join(FLOW_METHODS)}")
        key = context.partition_key
        files = video(storage, key)
        recipe = load_recipe(storage, profile, key)
        with np.load(files.gt_motion) as gt:
            params = gt["params"]
        frames = generate.first_frames(files.frames, recipe.n_frames)
        t0 = time.perf_counter()
        summary = training.build_flow_cache(frames, params, files.flow_cache(), flow_method=config.flow_method,
                                            name=key)
        full = training.build_flow_cache(frames, params, files.flow_cache(full_frame=True), flowfit=True, name=key)
        summary["bytes"] += full["bytes"]
        return dg.MaterializeResult(metadata={**summary, "seconds": round(time.perf_counter() - t0, 2),
                                              "epe_vs_exact_px": _cache_epe(files)})

    def train(spec: catalogue.Checkpoint, config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
        keys = [k for d in spec.datasets for k in datasets.dataset_keys(d, profile)]
        dirs = [video(storage, k).flow_cache(full_frame=spec.full_frame) for k in keys]
        missing = [k for k, d in zip(keys, dirs) if not FlowCache(d).params.is_file()]
        if missing:
            raise dg.Failure(f"flow caches missing for {', '.join(missing)}: materialize flow_cache_synthetic first")
        methods = sorted({training.cache_flow_method(d) for d in dirs})
        if len(methods) != 1:
            raise dg.Failure(f"the flow caches hold different flow methods ({', '.join(methods)}): rebuild them alike")
        dataset = training.PairDataset(dirs, use_flow=spec.use_flow)
        try:  # SYNTHSTAB_SCHEDULE picks another schedule for this data (e.g. paper-cpu)
            schedule = training.schedule_name(profile.name)
        except ValueError as err:
            raise dg.Failure(str(err)) from None
        train_cfg = training.SCHEDULES[schedule][spec.head]
        ckpt = storage.layout().checkpoint(profile.name, spec.name)
        model_config = None if spec.head == "fit" else ModelConfig(
            in_channels=4 if spec.use_flow else 2, out_features=4 if spec.head == "all" else 2)
        t0 = time.perf_counter()
        result = training.train_head(spec.head, dataset, train_cfg, model_config=model_config, checkpoint_path=ckpt,
                                     data={"datasets": list(spec.datasets), "profile": profile.name, "videos": keys,
                                           "flow_method": methods[0]},
                                     resume=config.resume, progress=False)
        exported = None
        if spec.head == "fit":  # what the default estimator loads: numpy weights, no torch at inference
            exported = export_inference(ckpt, storage.layout().checkpoint_inference(profile.name, spec.name))
        png = training.plot_history(result.history, title=spec.name)
        last = result.history[-1] if result.history else {}
        return dg.MaterializeResult(metadata={
            "checkpoint": dg.MetadataValue.path(str(ckpt)), "sha256": sha256_prefix(ckpt),
            **({"inference_weights": dg.MetadataValue.path(str(exported)), "inference_sha256": sha256_prefix(exported)}
               if exported else {}),
            "head": spec.head, "datasets": ", ".join(spec.datasets), "flow_method": methods[0],
            "pairs": len(dataset), "epochs": len(result.history), "schedule": schedule,
            "final_train_loss": last.get("train_loss"), "final_val_loss": last.get("val_loss"),
            "seconds": round(time.perf_counter() - t0, 1),
            "loss_curve": png_md(png, spec.name)})

    def model_asset(spec: catalogue.Checkpoint) -> dg.AssetsDefinition:
        # the training videos' flow caches only: the held-out test set never feeds a network
        training_caches = dg.AssetDep(flow_cache_synthetic, partition_mapping=partitions_of(spec.datasets, profile))

        @dg.asset(name=spec.name, group_name="learning", deps=[training_caches], description=spec.description)
        def _model(config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
            return train(spec, config, storage)

        return _model

    training_renders = dg.AssetDep("rendered_videos",
                                   partition_mapping=partitions_of(FLOW_TRAINING_DATASETS, profile))

    @dg.asset(name=FLOW_CHECKPOINT, group_name="learning", deps=[training_renders],
              description="SilverFlow: the coarse-to-fine optical-flow network trained on the training videos' "
                          "exact static flow (depth + poses; occlusions and movers masked), under their weather "
                          "and screen-fixed damage (lens drops, dense fog, night + block codec, H.264).")
    def f_flow(context: dg.AssetExecutionContext, config: TrainingConfig, storage: StorageRoot) -> dg.MaterializeResult:
        from pipeline.evaluation.flow_accuracy import load_flow_video
        from pipeline.training.flow_loop import FLOW_SCHEDULES, train_flow

        keys = [k for d in FLOW_TRAINING_DATASETS for k in datasets.dataset_keys(d, profile)]
        folders = [video(storage, k) for k in keys]
        missing = [k for k, f in zip(keys, folders) if not f.camera.is_file()]
        if missing:
            raise dg.Failure(f"rendered videos missing for {', '.join(missing)}: materialize rendered_videos first")
        if profile.name not in FLOW_SCHEDULES:
            raise dg.Failure(f"no SilverFlow schedule for profile {profile.name!r}")
        t0 = time.perf_counter()
        videos = [load_flow_video(f.folder, seed=i) for i, f in enumerate(folders)]
        context.log.info(f"{len(videos)} videos, {sum(len(v.pairs) for v in videos)} pairs loaded "
                         f"in {time.perf_counter() - t0:.0f} s")
        ckpt = storage.layout().checkpoint(profile.name, FLOW_CHECKPOINT)
        schedule = FLOW_SCHEDULES[profile.name]
        result = train_flow(videos, schedule, checkpoint_path=ckpt, resume=config.resume, progress=False,
                            data={"profile": profile.name, "videos": keys},
                            on_log=lambda e: context.log.info(f"step {e['step']}: EPE {e['train_epe']:.3f} px"))
        last = result.history[-1] if result.history else {}
        return dg.MaterializeResult(metadata={
            "checkpoint": dg.MetadataValue.path(str(ckpt)), "sha256": sha256_prefix(ckpt),
            "videos": len(videos), "pairs": sum(len(v.pairs) for v in videos), "steps": schedule.steps,
            "final_train_epe_px": last.get("train_epe"), "seconds": round(time.perf_counter() - t0, 1),
            "loss_curve": png_md(training.plot_flow_history(result.history, title="SilverFlow"), "SilverFlow")})

    return [flow_cache_synthetic, *(model_asset(spec) for spec in catalogue.CHECKPOINTS.values()), f_flow,
            shipped_weights_asset()]


def build_learning_checks(profile: datasets.Profile | None = None) -> list[dg.AssetChecksDefinition]:
    """The checks of every checkpoint asset (on ``models/<profile>/<name>.pt`` of the storage root)."""
    profile = profile or datasets.active_profile()

    def checkpoint_path(spec: catalogue.Checkpoint):
        return lambda storage: storage.layout().checkpoint(profile.name, spec.name)

    @dg.multi_asset_check(
        name=f"{FLOW_CHECKPOINT}_checks",
        specs=[dg.AssetCheckSpec("loads", asset=FLOW_CHECKPOINT, description="finite weights, known architecture"),
               dg.AssetCheckSpec("beats_dis", asset=FLOW_CHECKPOINT,
                                 description="held-out EPE below DIS's (the rendered adverse_test videos)")],
        description="Quality of SilverFlow's checkpoint against the exact flow of held-out videos.")
    def flow_checks(storage: StorageRoot):
        from pipeline.evaluation.flow_accuracy import check_flow_checkpoint

        held_out = [storage.layout().synthetic_video(profile.name, k) for k in datasets.dataset_keys("adverse_test", profile)]
        for outcome in check_flow_checkpoint(storage.layout().checkpoint(profile.name, FLOW_CHECKPOINT),
                                             [v.folder for v in held_out if v.camera.is_file()]):
            yield check_result(outcome, dg.AssetKey(FLOW_CHECKPOINT))

    return [*(checkpoint_check(spec, checkpoint_path(spec)) for spec in catalogue.CHECKPOINTS.values()), flow_checks]
