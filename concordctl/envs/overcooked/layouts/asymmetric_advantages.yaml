name: asymmetric_advantages
aliases: [unident_s]
dynamics: old
grid:
  - "XXXXXXXXX"
  - "O XSXOX S"
  - "X   P 1 X"
  - "X2  P   X"
  - "XXXDXDXXX"
orders:
  - [onion, onion, onion]
