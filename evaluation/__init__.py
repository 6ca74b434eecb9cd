"""Test data and experiment drivers (not shipped: the manifest excludes this folder from the extension zip).

The virtual range scanner, probe generators, face-model loaders, expression sets and the alignment and
expression experiments that scripts, benchmarks and tests use. May import ``core``; ``core`` never imports this.
"""
