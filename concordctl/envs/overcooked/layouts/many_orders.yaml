name: many_orders
aliases: []
paper_name: Many Orders
dynamics: old
grid:
  - "XPPPX"
  - "O1 2T"
  - "O   T"
  - "D   D"
  - "XXSXX"
orders:
  - [onion, onion, onion]
  - [tomato, tomato, tomato]
  - [onion, tomato, tomato]
recipe_values: [20, 20, 10]
recipe_times: [20, 20, 10]
