"""The check of a Solver subclass's class data against the solver contract
(``solvers.base.Solver``'s docstring), where the subclass is defined."""

from __future__ import annotations

import dataclasses

from qrbench.solvers.hints import Hints
from qrbench.solvers.mechanism import DAMPING


class ContractError(TypeError):
    """A Solver subclass that breaks the solver contract (missing or malformed class data)."""


def contract_problems(cls) -> list[str]:
    """What is wrong with the class data of a concrete Solver subclass (nothing: [])."""
    problems = []
    for attr, what in (("name", "the registry name, e.g. 'fem'"),
                       ("grid_fields", "names of the grid-spec integers, e.g. ('N_1', 'N_2')")):
        if not hasattr(cls, attr):
            problems.append(f"class attribute {attr} is missing ({what})")
    if problems:
        return problems
    fields = cls.grid_fields
    if not (isinstance(cls.name, str) and cls.name):
        problems.append(f"name must be a non-empty string, got {cls.name!r}")
    if not (isinstance(fields, tuple) and fields and all(isinstance(f, str) for f in fields)):
        return [*problems, f"grid_fields must be a non-empty tuple of names, got {fields!r}"]
    low = cls.min_grid
    if not (isinstance(low, tuple) and len(low) == len(fields)
            and all(isinstance(g, int) and g >= 1 for g in low)):  # fmt: skip
        problems.append(f"min_grid must be {len(fields)} integers >= 1 (one per grid field "
                        f"{', '.join(fields)}), got {low!r}")
    elif cls.grid_limit is not None and len(cls.grid_limit) != len(fields):
        problems.append(f"grid_limit must have one integer per grid field, got "
                        f"{cls.grid_limit!r}")
    if not isinstance(cls.grid_help, str):
        problems.append(f"grid_help must be a string, got {cls.grid_help!r}")
    if not (isinstance(cls.plan_bound, int) and cls.plan_bound >= 1):
        problems.append(f"plan_bound must be an integer >= 1, got {cls.plan_bound!r}")
    bad = sorted(set(cls.models_damping) - set(DAMPING))
    if bad:
        problems.append(f"models_damping names {bad[0]!r}, not one of {', '.join(DAMPING)}")
    # the harness's wishes were class data or hooks of Solver: each field of Hints now
    moved = [f.name for f in dataclasses.fields(Hints) if hasattr(cls, f.name)]
    if moved:
        problems.append(f"{moved[0]} is a hint for the harness now: declare "
                        f"hints = Hints({moved[0]}=...) (qrbench.solvers.hints)")
    if not isinstance(cls.options, dict):
        problems.append(f"options must be a dict of name -> default, got {cls.options!r}")
    elif not isinstance(cls.hints, Hints):
        problems.append(f"hints must be a qrbench.solvers.hints.Hints, got {cls.hints!r}")
    else:
        problems.extend(cls.hints.problems(cls.options))
    return problems
