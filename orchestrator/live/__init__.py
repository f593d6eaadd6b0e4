"""The live co-simulation: a paced run watched and tuned from outside while it goes on.

:mod:`orchestrator.live.opcua` serves a paced run (``robotrack run --real-time [FACTOR] --opcua
[ENDPOINT]``, ``Simulator.run(real_time=..., live=OpcUaServer(...))``) over OPC UA: every
recorded output as a variable node ``instance.variable`` with its unit as EngineeringUnits, and
the tunable parameters (the servo's kp, kd, ki) writable, set at the next communication point.
docs/real-time.md is the guide. This package's ``__init__`` imports nothing (asyncua is
imported when a server is made).
"""

#: where the server listens unless told otherwise: loopback, OPC UA's registered port
DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840/robotrack"
#: publications of the values per second of wall time, unless told otherwise
DEFAULT_RATE = 50.0
