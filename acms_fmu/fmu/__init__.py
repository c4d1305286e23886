"""The FMU runtime: the FMI slaves over model and control, exactly what an FMU bundles (``bootstrap.RUNTIME_FILES``).
May import control, model and names; the build tooling that packs these files is ``acms_fmu.packaging``."""
