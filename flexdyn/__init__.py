"""flexdyn: flexible panels clamped to bodies with prescribed large motion.

Pipeline (one subpackage per layer, imports flowing downwards): ``input`` (scene files)
-> ``fem`` (meshes, the UFL forms, modes, the full model's problem) -> ``kinematics``
(motion, clamp loads, a carrier's equations) -> ``timestep`` (the time-stepping core) ->
``models`` (linear/kg, nl, full behind one protocol) -> ``reports`` (compare, check,
converge, render), beside the leaves ``output``, ``plots``, ``columns``; the command line
(``cli``) on top. README.md, "Layout", says what each module holds.
"""

__version__ = "0.1.0"
