# The ball is not where the design data says: it rolled 4 cm along x and 3 cm along y on
# the table (z stays: it rests on the table). The twin learns where it is from the RGB-D
# sensor (Zhu §3), not from this file.
scene: space-ball
errors:
  ball.position.x: 0.04
  ball.position.y: -0.03
