name: asymmetric_advantages_s8
aliases: [unident_s8]
paper_name: Asy. Advantages
dynamics: old
grid:
  - "XXXXXXXXX"
  - "O XSXOX S"
  - "D   P   X"
  - "X2  P  1X"
  - "D   P   X"
  - "XXXSXOXDX"
orders:
  - [onion, onion, onion]
