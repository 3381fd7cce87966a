"""The Blender bridge: evaluated scene -> solver arrays (export, materials, topology),
solver results -> colour attributes (writeback, outputs), the records of what was
written, the built-in scenes as Blender objects, and Cycles as the outside oracle."""
