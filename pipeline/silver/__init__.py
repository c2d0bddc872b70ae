"""Silver in Python: procedural city scenes, a shaky first-person camera, weather and night,
and exact motion ground truth from hypothetical objects (paper, sections "Silver" and
"Ground-truth Generation").

Modules: ``recipe`` (seeded scene parameters), ``textures`` (procedural images, one module
per material family), ``world`` (shared data types and conventions), ``mesh``
(mesh-building primitives, transforms, per-material merging), ``city`` (the city's parts:
texture atlases and materials, streets, buildings, props, vehicles, people, sky),
``scene`` (recipe -> world, :func:`~pipeline.silver.scene.build_world`), ``camera`` (agent
path + shake), ``render`` (the only pyrender import), ``gl_hooks`` (the OpenGL beneath it:
shader edits, uniform cache, shadow-map textures), ``weather`` (rain, fog, snow, night as
depth-aware post-processing, one parameter table), ``ground_truth`` (Algorithm 1, XML,
per-pair fit, exact flow), ``exact_flow`` (exact static flow from depth and poses),
``generate`` (one video end to end), ``datasets`` (which recipes make up each dataset),
``previews`` (frame strips, contact sheets). Rendering speed is measured by
:mod:`pipeline.evaluation.render_benchmark`.
"""
