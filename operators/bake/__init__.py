"""One bake: its settings, the pipeline (prepare -> solve -> finish), the live modal
bake and its in-memory state, subsets, the reference solve and the operators."""
