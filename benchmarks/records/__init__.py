"""What a result is and where it is kept: the identity that keys every row and cached result
by what determines it (``identity``), the row store with its locks (``store``) and atomic,
never-clobbering writes of files (``io``)."""
