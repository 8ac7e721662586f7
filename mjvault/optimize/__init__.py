"""Control optimisation around the physics core: constraints, seeds, search."""
