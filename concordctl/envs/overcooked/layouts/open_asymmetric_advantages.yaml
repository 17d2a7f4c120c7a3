name: open_asymmetric_advantages
aliases: [unident_open]
paper_name: Open Asy. Advantages
dynamics: old
grid:
  - "XXXXXXXXX"
  - "X   P 2 O"
  - "X   P 1 T"
  - "D       X"
  - "XSXXXXXXX"
orders:
  - [onion, onion, onion]
  - [tomato, tomato, tomato]
  - [onion, tomato, tomato]
recipe_values: [20, 20, 10]
recipe_times: [20, 20, 10]
