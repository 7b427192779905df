# A flow mapping that is never closed.
version: 1
name: bad-syntax
cell: {name: x, backend: {name: fake}
bins: {}
