"""calibrate: fitting micromech parameters to laboratory tests, with uncertainty.

Modules (imported on use, so that ``calibrate.data`` stays free of JAX):

* :mod:`calibrate.data` - laboratory data readers (CSV, KFSDB);
* :mod:`calibrate.config` - the TOML configuration;
* :mod:`calibrate.cli` - ``run(config_path, out, plots, max_iter, progress)``, behind
  ``micromech calibrate``;
* :mod:`calibrate.model`, :mod:`calibrate.objective`, :mod:`calibrate.transforms` - the
  batched forward model, residuals with exact Jacobians, fitted coordinates;
* :mod:`calibrate.optimise`, :mod:`calibrate.uncertainty`, :mod:`calibrate.profile` -
  optimisers, standard errors and identifiability, profiles;
* :mod:`calibrate.sensitivity`, :mod:`calibrate.plots` - sensitivities and figures;
* :mod:`calibrate.twin`, :mod:`calibrate.compare` - the twin experiment, the optimiser
  comparison.

See docs/calibration.md.
"""
