name: canteen
description: >-
  A 100 x 25 m canteen: 36 tables in two blocks either side of a 9 m main aisle, 3 m lanes
  between table columns, and a serving counter at the east end with a slow queue along it.
  Aisle traffic keeps right (eastbound walkers south of the centre line, westbound north);
  diners cross the aisle along the lanes. 0.081 pedestrians per square metre (203 people),
  as in the paper's Canteen scene.
bounds: [0, 0, 100, 25]
walls:
  # The hall, with a 6 m entrance in the west wall.
  - [[0, 9], [0, 0], [100, 0], [100, 25], [0, 25], [0, 15]]
obstacles:
  - {name: counter, polygon: [[93, 4], [95, 4], [95, 21], [93, 21], [93, 4]]}
  - {name: table-1, polygon: [[6, 3.0], [12, 3.0], [12, 4.2], [6, 4.2], [6, 3.0]]}
  - {name: table-2, polygon: [[6, 6.5], [12, 6.5], [12, 7.7], [6, 7.7], [6, 6.5]]}
  - {name: table-3, polygon: [[6, 16.5], [12, 16.5], [12, 17.7], [6, 17.7], [6, 16.5]]}
  - {name: table-4, polygon: [[6, 20.0], [12, 20.0], [12, 21.2], [6, 21.2], [6, 20.0]]}
  - {name: table-5, polygon: [[15, 3.0], [21, 3.0], [21, 4.2], [15, 4.2], [15, 3.0]]}
  - {name: table-6, polygon: [[15, 6.5], [21, 6.5], [21, 7.7], [15, 7.7], [15, 6.5]]}
  - {name: table-7, polygon: [[15, 16.5], [21, 16.5], [21, 17.7], [15, 17.7], [15, 16.5]]}
  - {name: table-8, polygon: [[15, 20.0], [21, 20.0], [21, 21.2], [15, 21.2], [15, 20.0]]}
  - {name: table-9, polygon: [[24, 3.0], [30, 3.0], [30, 4.2], [24, 4.2], [24, 3.0]]}
  - {name: table-10, polygon: [[24, 6.5], [30, 6.5], [30, 7.7], [24, 7.7], [24, 6.5]]}
  - {name: table-11, polygon: [[24, 16.5], [30, 16.5], [30, 17.7], [24, 17.7], [24, 16.5]]}
  - {name: table-12, polygon: [[24, 20.0], [30, 20.0], [30, 21.2], [24, 21.2], [24, 20.0]]}
  - {name: table-13, polygon: [[33, 3.0], [39, 3.0], [39, 4.2], [33, 4.2], [33, 3.0]]}
  - {name: table-14, polygon: [[33, 6.5], [39, 6.5], [39, 7.7], [33, 7.7], [33, 6.5]]}
  - {name: table-15, polygon: [[33, 16.5], [39, 16.5], [39, 17.7], [33, 17.7], [33, 16.5]]}
  - {name: table-16, polygon: [[33, 20.0], [39, 20.0], [39, 21.2], [33, 21.2], [33, 20.0]]}
  - {name: table-17, polygon: [[42, 3.0], [48, 3.0], [48, 4.2], [42, 4.2], [42, 3.0]]}
  - {name: table-18, polygon: [[42, 6.5], [48, 6.5], [48, 7.7], [42, 7.7], [42, 6.5]]}
  - {name: table-19, polygon: [[42, 16.5], [48, 16.5], [48, 17.7], [42, 17.7], [42, 16.5]]}
  - {name: table-20, polygon: [[42, 20.0], [48, 20.0], [48, 21.2], [42, 21.2], [42, 20.0]]}
  - {name: table-21, polygon: [[51, 3.0], [57, 3.0], [57, 4.2], [51, 4.2], [51, 3.0]]}
  - {name: table-22, polygon: [[51, 6.5], [57, 6.5], [57, 7.7], [51, 7.7], [51, 6.5]]}
  - {name: table-23, polygon: [[51, 16.5], [57, 16.5], [57, 17.7], [51, 17.7], [51, 16.5]]}
  - {name: table-24, polygon: [[51, 20.0], [57, 20.0], [57, 21.2], [51, 21.2], [51, 20.0]]}
  - {name: table-25, polygon: [[60, 3.0], [66, 3.0], [66, 4.2], [60, 4.2], [60, 3.0]]}
  - {name: table-26, polygon: [[60, 6.5], [66, 6.5], [66, 7.7], [60, 7.7], [60, 6.5]]}
  - {name: table-27, polygon: [[60, 16.5], [66, 16.5], [66, 17.7], [60, 17.7], [60, 16.5]]}
  - {name: table-28, polygon: [[60, 20.0], [66, 20.0], [66, 21.2], [60, 21.2], [60, 20.0]]}
  - {name: table-29, polygon: [[69, 3.0], [75, 3.0], [75, 4.2], [69, 4.2], [69, 3.0]]}
  - {name: table-30, polygon: [[69, 6.5], [75, 6.5], [75, 7.7], [69, 7.7], [69, 6.5]]}
  - {name: table-31, polygon: [[69, 16.5], [75, 16.5], [75, 17.7], [69, 17.7], [69, 16.5]]}
  - {name: table-32, polygon: [[69, 20.0], [75, 20.0], [75, 21.2], [69, 21.2], [69, 20.0]]}
  - {name: table-33, polygon: [[78, 3.0], [84, 3.0], [84, 4.2], [78, 4.2], [78, 3.0]]}
  - {name: table-34, polygon: [[78, 6.5], [84, 6.5], [84, 7.7], [78, 7.7], [78, 6.5]]}
  - {name: table-35, polygon: [[78, 16.5], [84, 16.5], [84, 17.7], [78, 17.7], [78, 16.5]]}
  - {name: table-36, polygon: [[78, 20.0], [84, 20.0], [84, 21.2], [78, 21.2], [78, 20.0]]}
pedestrians:
  - name: queue
    count: 30
    speed: {mean: 0.5, std: 0.1, min: 0.3, max: 0.8}
    route:
      # Up along the counter, back down a lane further west.
      loop: [[90.5, 6], [90.5, 19], [88, 19], [88, 6]]
      width: 0.6
  - name: aisle-eastbound
    count: 57
    route:
      sources: [{center: [2, 12], size: [2, 5]}]
      via: [[30, 12], [60, 12]]
      sinks: [{center: [86, 12], size: [2, 5]}]
      width: 2
      keep_right: 1.5
  - name: aisle-westbound
    count: 56
    route:
      sources: [{center: [86, 12], size: [2, 5]}]
      via: [[60, 12], [30, 12]]
      sinks: [{center: [2, 12], size: [2, 5]}]
      width: 2
      keep_right: 1.5
  - name: diners-southbound
    count: 30
    route:
      # North end of the odd lanes to their south end.
      sources: [{center: [13.5, 23.5], size: [2, 1.5]}, {center: [31.5, 23.5], size: [2, 1.5]},
                {center: [49.5, 23.5], size: [2, 1.5]}, {center: [67.5, 23.5], size: [2, 1.5]}]
      sinks: [{center: [13.5, 1.5], size: [2, 1.5]}, {center: [31.5, 1.5], size: [2, 1.5]},
              {center: [49.5, 1.5], size: [2, 1.5]}, {center: [67.5, 1.5], size: [2, 1.5]}]
      paired: true
      width: 1
  - name: diners-northbound
    count: 30
    route:
      sources: [{center: [22.5, 1.5], size: [2, 1.5]}, {center: [40.5, 1.5], size: [2, 1.5]},
                {center: [58.5, 1.5], size: [2, 1.5]}, {center: [76.5, 1.5], size: [2, 1.5]}]
      sinks: [{center: [22.5, 23.5], size: [2, 1.5]}, {center: [40.5, 23.5], size: [2, 1.5]},
              {center: [58.5, 23.5], size: [2, 1.5]}, {center: [76.5, 23.5], size: [2, 1.5]}]
      paired: true
      width: 1
robot:
  radius: 0.2
  max_speed: 0.7
  starts: [[5, 12, 0], [86, 12, 3.1416], [45, 12, 0]]
  tasks:
    - {start: [3, 12, 0], goal: [86, 12]}
    - {start: [86, 13, 3.1416], goal: [3, 13]}
    - {start: [13.5, 23, -1.5708], goal: [40.5, 2]}
  patrol: [[5, 12], [86, 12], [86, 13], [5, 13]]
