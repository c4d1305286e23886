"""The FMU runtime: the FMI slaves over model and control, exactly what an FMU bundles (bootstrap.RUNTIME_FILES).
May import control, model, names and validation; the tooling that builds FMUs is acms_fmu.packaging."""
