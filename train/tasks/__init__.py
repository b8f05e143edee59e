"""Tasks: a network bound to its inputs, loss and predictions; built from a spec, a checkpoint or weights."""
