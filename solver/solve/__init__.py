"""The minimisation of one pose: the template's set-up, the iteration (the vertex step, the rigid pose step, its
acceleration), the deformation-transfer start, the last step (penetrations out) and the result."""
