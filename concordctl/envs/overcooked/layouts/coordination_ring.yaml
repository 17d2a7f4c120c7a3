name: coordination_ring
aliases: [random1]
paper_name: Coord. Ring
dynamics: old
grid:
  - "XXXPX"
  - "X 1 P"
  - "D2X X"
  - "O   X"
  - "XOSXX"
orders:
  - [onion, onion, onion]
