"""flexarm: dynamics and order reduction of planar flexible-link manipulators."""
