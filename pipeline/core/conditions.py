"""The condition vocabulary: the one set of names for weather and light, everywhere.

Real clips (``manifest.csv``), Silver's recipes, the screen-space degradations of the test
beds, the metric tables and the report all name a condition with one of
:data:`CONDITIONS`. ``normal`` is the paper's word for good weather by day (Table 2's
column, the VSNC35 data set); the other four are the paper's adverse conditions.

Test beds may add degradations that are not weather (:data:`EXTRA_CONDITIONS`); they are
named here too, so no module invents its own spelling. Words other modules used before
(``clean``, ``none``, ``lowlight``) are accepted on input only, through
:func:`canonical_condition`, and never written.
"""

from __future__ import annotations

#: Good weather by day, then the paper's four adverse conditions, in the paper's order.
NORMAL = "normal"
CONDITIONS = (NORMAL, "fog", "rain", "snow", "night")
ADVERSE_CONDITIONS = CONDITIONS[1:]
#: The test beds' harder versions of fog and night, drops on the lens, and both dense fog
#: and drops (a car driving through fog in the rain: the drops keep the contrast the haze
#: takes from the scene) (:mod:`pipeline.core.degrade`): what real adverse footage adds to
#: the paper's conditions.
HARD_CONDITIONS = ("dense-fog", "lens-drops", "night-codec", "fog-drops")
#: Degradations of the test beds beyond the five: sensor noise alone, and the hard ones.
EXTRA_CONDITIONS = ("noise",) + HARD_CONDITIONS
#: Earlier spellings, read (a CLI argument, an old JSON file) but never written.
ALIASES = {"clean": NORMAL, "none": NORMAL, "lowlight": "night"}


def canonical_condition(name: str) -> str:
    """The vocabulary's name for ``name`` (an alias mapped, case and spaces ignored).

    Raises
    ------
    ValueError
        For a name that is neither a condition, an extra condition nor an alias.
    """
    key = str(name).strip().lower().replace("_", "-")
    key = ALIASES.get(key, key)
    if key not in CONDITIONS and key not in EXTRA_CONDITIONS:
        known = ", ".join(CONDITIONS + EXTRA_CONDITIONS)
        raise ValueError(f"unknown condition {name!r}; choose one of {known}")
    return key


def is_adverse(name: str) -> bool:
    """Whether a condition is one of the paper's adverse ones (an alias is mapped first)."""
    return canonical_condition(name) in ADVERSE_CONDITIONS
