"""Recordings of a mission: every message of a namespace in one MCAP file (``swarm-record``).

``schemas`` turns the protocol's message types into JSON Schemas Foxglove can parse and
names topics without the namespace, ``jsonform`` is a message's JSON in a recording,
``foxglove_channels`` derives channels in Foxglove's own schemas (the 3D scene, poses,
belief grids), ``writer`` writes MCAP files without Zenoh, ``recorder`` subscribes and
feeds a writer, ``reader`` reads a file back into typed messages, ``figures`` redraws a
mission from it, and ``layout`` makes the Foxglove layout of docs/foxglove-layout.json.
"""
