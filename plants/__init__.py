"""Plant models.  Each sub-package holds one plant: its dynamics, parameters and safe output.

A plant never imports a transport or the smric core: the core depends on plants, not the reverse.
"""
