"""flexdyn: flexible panels clamped to bodies with prescribed large motion.

Pipeline (one module per stage): scene -> mesh -> forms -> modes -> reduce -> motion ->
integrate -> full -> compare -> viz, with the command line (``cli``) on top.
"""

__version__ = "0.1.0"
