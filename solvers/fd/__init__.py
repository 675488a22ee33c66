"""The finite-difference grids of the paper: the fixed grid (``fixed``), the variable grid
(``variable``) and its fourth-order variant (``variable4``, with ``stencils4``), sharing the tip
node, damping terms (``common``) and the compiled time loop (``march``)."""
