"""Alternative simulation backends. ``neolane.backends.sumo``: the controllers inside
Eclipse SUMO (needs the ``sumo`` extra; SUMO itself is imported lazily)."""
