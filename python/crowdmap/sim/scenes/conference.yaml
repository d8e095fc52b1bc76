name: conference
description: >-
  A 100 x 50 m conference venue: two exhibition halls with nine booths each, joined by a
  10 m north-south corridor through four 6 m doors. Visitors tour each hall; a sparse stream
  walks between the halls through the corridor, keeping right. 0.045 pedestrians per
  square metre (225 people), as in the paper's Conference Venue scene.
bounds: [0, 0, 100, 50]
walls:
  - [[0, 0], [100, 0], [100, 50], [0, 50], [0, 0]]
  # Corridor walls with 6 m doors at y 7-13 and 37-43 on both sides.
  - [[45, 0], [45, 7]]
  - [[45, 13], [45, 37]]
  - [[45, 43], [45, 50]]
  - [[55, 0], [55, 7]]
  - [[55, 13], [55, 37]]
  - [[55, 43], [55, 50]]
obstacles:
  - {name: booth-a1, polygon: [[8, 8], [12, 8], [12, 11], [8, 11], [8, 8]]}
  - {name: booth-a2, polygon: [[19, 8], [23, 8], [23, 11], [19, 11], [19, 8]]}
  - {name: booth-a3, polygon: [[30, 8], [34, 8], [34, 11], [30, 11], [30, 8]]}
  - {name: booth-a4, polygon: [[8, 22], [12, 22], [12, 25], [8, 25], [8, 22]]}
  - {name: booth-a5, polygon: [[19, 22], [23, 22], [23, 25], [19, 25], [19, 22]]}
  - {name: booth-a6, polygon: [[30, 22], [34, 22], [34, 25], [30, 25], [30, 22]]}
  - {name: booth-a7, polygon: [[8, 36], [12, 36], [12, 39], [8, 39], [8, 36]]}
  - {name: booth-a8, polygon: [[19, 36], [23, 36], [23, 39], [19, 39], [19, 36]]}
  - {name: booth-a9, polygon: [[30, 36], [34, 36], [34, 39], [30, 39], [30, 36]]}
  - {name: booth-b1, polygon: [[63, 8], [67, 8], [67, 11], [63, 11], [63, 8]]}
  - {name: booth-b2, polygon: [[74, 8], [78, 8], [78, 11], [74, 11], [74, 8]]}
  - {name: booth-b3, polygon: [[85, 8], [89, 8], [89, 11], [85, 11], [85, 8]]}
  - {name: booth-b4, polygon: [[63, 22], [67, 22], [67, 25], [63, 25], [63, 22]]}
  - {name: booth-b5, polygon: [[74, 22], [78, 22], [78, 25], [74, 25], [74, 22]]}
  - {name: booth-b6, polygon: [[85, 22], [89, 22], [89, 25], [85, 25], [85, 22]]}
  - {name: booth-b7, polygon: [[63, 36], [67, 36], [67, 39], [63, 39], [63, 36]]}
  - {name: booth-b8, polygon: [[74, 36], [78, 36], [78, 39], [74, 39], [74, 36]]}
  - {name: booth-b9, polygon: [[85, 36], [89, 36], [89, 39], [85, 39], [85, 36]]}
pedestrians:
  - name: visitors-hall-a
    count: 70
    route:
      # A serpentine tour between the booth rows, back along the west wall.
      loop: [[5, 5], [38, 5], [38, 17], [5, 17], [5, 30], [38, 30], [38, 45], [5, 45]]
      width: 2
  - name: visitors-hall-b
    count: 70
    route:
      loop: [[62, 5], [95, 5], [95, 17], [62, 17], [62, 30], [95, 30], [95, 45], [62, 45]]
      width: 2
  - name: hall-a-to-b
    count: 42
    route:
      # Straight through each door, then down the corridor.
      sources: [{center: [40, 40], size: [3, 3]}]
      via: [[43, 40], [47, 40], [50, 36], [50, 14], [53, 10], [57, 10]]
      sinks: [{center: [60, 10], size: [3, 3]}]
      width: 1
      keep_right: 1
  - name: hall-b-to-a
    count: 43
    route:
      sources: [{center: [60, 10], size: [3, 3]}]
      via: [[57, 10], [53, 10], [50, 14], [50, 36], [47, 40], [43, 40]]
      sinks: [{center: [40, 40], size: [3, 3]}]
      width: 1
      keep_right: 1
robot:
  radius: 0.2
  max_speed: 0.7
  starts: [[5, 5, 0], [50, 25, 1.5708], [95, 45, 3.1416]]
  tasks:
    - {start: [5, 5, 0], goal: [95, 45]}
    - {start: [40, 45, 0], goal: [60, 5]}
    - {start: [50, 3, 1.5708], goal: [50, 47]}
  # Hall A's aisles, then through the north door, down the corridor and back through the
  # south door (222 m, about 6 minutes at 0.6 m/s).
  patrol: [[5, 5], [38, 5], [38, 17], [5, 17], [5, 30], [38, 30], [38, 40], [47, 40],
           [50, 36], [50, 14], [47, 10], [38, 10], [38, 5]]
