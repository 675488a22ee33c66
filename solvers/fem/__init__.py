"""Beam finite elements with a moving node at the joint (``moving_node``): element matrices
and assembly (``matrices``) and the frozen-frame eigenproblem that bounds the step
(``frozen``)."""
