"""The time-stepping core of every model (FORMULATION.md sections 3, 4, 5 and 9).

- :mod:`.jit`: the one switch for compiled loops (numba), and their Python fallback;
- :mod:`.alpha`: the generalized-alpha coefficients (Chung & Hulbert 1993) and the Newmark
  update, with the dense solve of a step's small system;
- :mod:`.grid`: the fixed-step time grid, the step-count and default-step rules, states;
- :mod:`.control`: the one error control: the Zienkiewicz-Xie local error estimate, the
  tolerance rule that gives ``rtol`` one meaning in every model, the step controller;
- :mod:`.hermite`: cubic Hermite output between the ends of a step;
- :mod:`.table`: cubic interpolation of sampled coefficients (motion, operators);
- :mod:`.linear`: the chunked fixed-step loops of linear time-varying systems;
- :mod:`.adaptive`: the compiled error-controlled loop of linear time-varying systems.

The models call these; none keeps a generalized-alpha, an error estimate, a controller or an
output interpolation of its own. Nothing here imports the finite-element stack.
"""
