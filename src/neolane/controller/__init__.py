"""The controller layer: everything that decides a lane change and everything the
simulators share, as compiled pure functions (IDM, MOBIL, NEO's incentives, the
lane-change models and their dispatch, the decision + application phase, the incident
broadcast, the insertion speed) and the compiled run record. The engine and the SUMO
backend both call it; it imports neither. This file imports nothing (the model names are in
``neolane.codes``, which settings read without loading numba)."""
