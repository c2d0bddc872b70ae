"""Procedural textures for the synthetic city (RGB uint8, seeded, fast), one material family
per module.

A motion estimator sees texture, not polygons, so the scene's detail lives here: facades
(window grids with frames, sills and varied glass; brick with mortar and per-brick colour;
concrete panels with stains; plaster with cornices; curtain-wall glass; ground floors with
shop fronts, signs with text, doors and graffiti shutters), asphalt (grain, aggregate,
cracks, patches, manholes), road markings, pavers, kerbs, grass, dirt, bark, foliage,
number plates, bench wood, metal, plastic, signs, clothing and faces.

Modules: ``basics`` (noise, grain, colours, blending), ``lettering`` (text fitted into a
box), ``atlas`` (packing tiles into one image with UV rectangles), ``walls`` (facade styles,
brick, stone, concrete, plaster, siding, cornices, roofs), ``facades`` (windows, shop
fronts, doors, shutters, night emission), ``ground`` (asphalt, paint, pavers, kerbs, grass,
dirt, snow, the wet look), ``plants`` (foliage, bark), ``props`` (wood, metal, plastic,
bags, sign faces), ``vehicles`` (plates, wheels, car details), ``people`` (heads, cloth).
:mod:`pipeline.silver.city.atlases` packs their tiles into the scene's atlases.

Conventions
-----------
- Every generator takes ``rng: np.random.Generator`` and returns (H, W, 3) uint8 RGB.
- Work is done in float32 RGB in [0, 1]; :func:`~.basics.to_u8` converts at the end.
- Noise is synthesised in the Fourier domain, so it is periodic: tiles that repeat over
  neighbouring quads meet without seams (brick courses are sized to divide the tile too).
- Physical sizes are in metres; ``ppm`` is texels per metre.
- :func:`~.atlas.pack_atlas` packs named tiles into one image and returns UV rectangles
  ``(u0, v0, u1, v1)`` in the OpenGL/glTF convention trimesh and pyrender use: ``u`` right,
  ``v`` **up** (``v = 0`` is the image's bottom row). Tiles get replicated gutters so
  mipmapping does not bleed neighbours into each other.
"""
