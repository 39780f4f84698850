"""Experiments: factorial grids of run settings times seeds, executed locally or on Ray,
stored in a resumable DuckDB file, turned into the paper's figures and a report."""
