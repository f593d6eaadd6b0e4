"""The system as data: what runs, described and checked before anything is built or run.

- :mod:`.description`: components, connections, the experiment, the FMUs' model descriptions,
  validation and the Gauss-Seidel order;
- :mod:`.scenario`: a system and an experiment from a TOML scenario file;
- :mod:`.cycles`: a cycle of moves, its ``[cycle]`` table and system;
- :mod:`.identified`: the ``[identification]`` table, where a plant's values come from;
- :mod:`.moves`: a move of the track; :mod:`.track`: the paper's numbers, once.

The lowest of the core's rooms: it imports nothing of the builder, the engine or the measures
(docs/architecture.md).
"""
