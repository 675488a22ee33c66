"""The Galerkin method with time-dependent modes of the overhang (``modal``), its modes and
integrals tabulated over the overhang length (``table``)."""
