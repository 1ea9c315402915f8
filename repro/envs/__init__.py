"""The robot and its world. The gymnasium id `repro/ICubDevelop-v0` is registered by `import repro` (any import of
this package runs it first)."""
