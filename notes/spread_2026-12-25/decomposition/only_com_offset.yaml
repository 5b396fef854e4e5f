astrobee:
  com_offset:
  - 0.003
  - -0.002
  - 0.002
  seed: 0
description: only_com_offset
name: only_com_offset
