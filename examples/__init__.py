"""The examples: a controller of your own (pd_controller), the plant FMU under fmpy
(simulate_plant), a campaign spec (campaign_world.toml) and a notebook (first_flight.ipynb).

Installed with the package as ``acms_fmu.examples``: ``acms examples`` lists them and
``acms examples --copy DIR`` copies them where you work; from anywhere,
``acms simulate helix --controller acms_fmu.examples.pd_controller:PDController`` flies the
installed PD controller. In a clone they are ``examples.*`` from the repository's root.
"""
