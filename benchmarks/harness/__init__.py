"""The benchmark harness: the declared matrix of cases, methods and grids (``matrix``), one
measured run (``runs``) against its converged reference (``references``), the search for each
method's cheapest run at each error (``search``, pure, driven by ``frontier``), its check by a
dense scan (``scan``), the bench that plans, executes and stores the searches (``runner``) and
advice for a user's case (``advice``)."""
