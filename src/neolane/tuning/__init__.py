"""Tuning settings with Optuna: the tune file (``tune_file``), the study and its held-out
evaluation (``study``), its figures (``figures``); ``command`` owns ``neolane tune``."""
