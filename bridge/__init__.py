"""MAVLink bridge (PX4 simulator API and ground-station link) over the plant FMU.

Not built yet: see the open issue "The MAVLink bridge". The package exists so that the
project layout is the one users and the README describe.
"""
