name: forced_coordination
aliases: [random0]
dynamics: old
grid:
  - "XXXPX"
  - "O X1P"
  - "O2X X"
  - "D X X"
  - "XXXSX"
orders:
  - [onion, onion, onion]
