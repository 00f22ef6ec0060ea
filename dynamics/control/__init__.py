"""Leg controllers of the closed-loop simulation: one interface (dynamics.control.base), one module
per family, chosen by name through dynamics.control.registry."""
