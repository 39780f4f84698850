"""The paper's programme: its four experiments (``experiments``), their figures and report
(``figures``, ``report``), the studies around them (``variations``, ``ablations``,
``sensitivity`` with the sweep files of ``sweeps/``, ``studies``) and their pages
(``pages``); ``command`` owns ``neolane reproduce | ablations | sensitivity | report``."""
