"""MAVLink bridge over the plant FMU (MAVLink 2, pymavlink); its commands are ``acms_fmu.cli.bridge``.
May import cosim, viewer, sim, fmu, control, model, names and validation.

- ``px4``: PX4's simulator API, TCP server, lockstep (``acms bridge px4``)
- ``gcs``: ground-station / external-controller link on UDP (``acms bridge gcs``)
- ``autopilot``: our controller as an external autopilot of the simulator API (``acms autopilot``)
- ``airframe``: PX4 SITL airframe file from the parameters (``acms bridge airframe``)
- ``vehicle``: the vehicle both links host (plant FMU, held actuator setpoints, sensors, clock)
- ``encoding``: MAVLink endpoints, counted sends, MAVLink's units, the state vectors
- ``wire``: every field sent saturated to its type, datagrams parsed on their own
- ``mapping``: normalized actuator controls to thrusts and tensions
- ``plant_host``: the plant FMU hosted through fmpy
- ``sensors``, ``frames``, ``geomagnetic``: what the autopilot's sensors read, in MAVLink's frames
"""
