"""Light transport: form factors (analytic kernels, near field, compiled kernels),
direct light, and the storages of the form-factor matrix."""
