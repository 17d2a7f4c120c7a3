name: cramped_room
aliases: []
dynamics: old
grid:
  - "XXPXX"
  - "O  2O"
  - "X1  X"
  - "XDXSX"
orders:
  - [onion, onion, onion]
