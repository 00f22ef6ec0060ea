"""Identification of the unknown part of a system by a BP network trained on the whole system's
input-output data with the modified Levenberg-Marquardt method (thesis ch. 4, Eq. 81-92):
``network`` (the single-hidden-layer network and its Jacobians), ``lm`` (the training),
``cases`` (the thesis's case studies: their systems and data)."""
