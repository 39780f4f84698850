"""Runs: factorial grids of run settings times seeds (``grid``), executed locally or on
Ray (``executor``) into a resumable DuckDB store (``store``), looked at (``results``) and
replayed bit for bit (``replay``); ``command`` owns ``neolane sweep | results | replay``."""
