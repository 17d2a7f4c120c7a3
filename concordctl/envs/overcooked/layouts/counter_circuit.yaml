name: counter_circuit
aliases: [random3]
dynamics: old
grid:
  - "XXXPPXXX"
  - "X  2   X"
  - "D XXXX S"
  - "X  1   X"
  - "XXXOOXXX"
orders:
  - [onion, onion, onion]
