"""Silver in Python: procedural city scenes, a shaky first-person camera, weather and night,
and exact motion ground truth from hypothetical objects (paper, sections "Silver" and
"Ground-truth Generation").

Modules: ``recipe`` (seeded scene parameters), ``textures`` (procedural images),
``world`` (shared data types and conventions), ``scene`` (recipe -> geometry),
``camera`` (agent path + shake), ``render`` (the only pyrender import), ``weather``
(rain, fog, snow, night as depth-aware post-processing), ``ground_truth`` (Algorithm 1,
XML, per-pair fit, exact flow).
"""
