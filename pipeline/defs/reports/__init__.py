"""Reports: affine accuracy (Table 4) and the papermill report notebook."""
