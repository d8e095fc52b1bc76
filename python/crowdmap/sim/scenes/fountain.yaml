name: fountain
description: >-
  A 50 x 50 m plaza around a central fountain (radius 5 m). Most people circulate
  counter-clockwise around the fountain; the others cross between the four entrances,
  passing the fountain on their right. Lamp posts and planters give a lidar landmarks.
  0.130 pedestrians per square metre (325 people), as in the paper's Fountain scene.
bounds: [0, 0, 50, 50]
walls:
  # The plaza's edge, with a 6 m entrance in the middle of each side.
  - [[22, 0], [0, 0], [0, 22]]
  - [[0, 28], [0, 50], [22, 50]]
  - [[28, 50], [50, 50], [50, 28]]
  - [[50, 22], [50, 0], [28, 0]]
obstacles:
  - {name: fountain, circle: {center: [25, 25], radius: 5}}
  - {name: planter-sw, circle: {center: [7, 7], radius: 1.5}}
  - {name: planter-se, circle: {center: [43, 7], radius: 1.5}}
  - {name: planter-ne, circle: {center: [43, 43], radius: 1.5}}
  - {name: planter-nw, circle: {center: [7, 43], radius: 1.5}}
  - {name: lamp-1, circle: {center: [38.9, 30.7], radius: 0.2}}
  - {name: lamp-2, circle: {center: [30.7, 38.9], radius: 0.2}}
  - {name: lamp-3, circle: {center: [19.3, 38.9], radius: 0.2}}
  - {name: lamp-4, circle: {center: [11.1, 30.7], radius: 0.2}}
  - {name: lamp-5, circle: {center: [11.1, 19.3], radius: 0.2}}
  - {name: lamp-6, circle: {center: [19.3, 11.1], radius: 0.2}}
  - {name: lamp-7, circle: {center: [30.7, 11.1], radius: 0.2}}
  - {name: lamp-8, circle: {center: [38.9, 19.3], radius: 0.2}}
pedestrians:
  - name: circulating
    density: 0.066
    route:
      # Counter-clockwise around the fountain at radius 9 m, spread over a 4 m wide ring.
      loop: [[34.0, 25.0], [33.31, 28.44], [31.36, 31.36], [28.44, 33.31], [25.0, 34.0],
             [21.56, 33.31], [18.64, 31.36], [16.69, 28.44], [16.0, 25.0], [16.69, 21.56],
             [18.64, 18.64], [21.56, 16.69], [25.0, 16.0], [28.44, 16.69], [31.36, 18.64],
             [33.31, 21.56]]
      width: 4
  - name: north-to-south
    density: 0.016
    route:
      sources: [{center: [25, 48], size: [5, 2]}]
      via: [[13, 25]]
      sinks: [{center: [25, 2], size: [5, 2]}]
      width: 2
  - name: south-to-north
    density: 0.016
    route:
      sources: [{center: [25, 2], size: [5, 2]}]
      via: [[37, 25]]
      sinks: [{center: [25, 48], size: [5, 2]}]
      width: 2
  - name: west-to-east
    density: 0.016
    route:
      sources: [{center: [2, 25], size: [2, 5]}]
      via: [[25, 13]]
      sinks: [{center: [48, 25], size: [2, 5]}]
      width: 2
  - name: east-to-west
    density: 0.016
    route:
      sources: [{center: [48, 25], size: [2, 5]}]
      via: [[25, 37]]
      sinks: [{center: [2, 25], size: [2, 5]}]
      width: 2
robot:
  radius: 0.2
  max_speed: 0.7
  starts: [[25, 14, 0], [14, 25, -1.5708], [36, 25, 1.5708], [25, 36, 3.1416]]
  tasks:
    - {start: [4, 25, 0], goal: [46, 25]}
    - {start: [25, 4, 1.5708], goal: [25, 46]}
    - {start: [12, 12, 0.7854], goal: [38, 38]}
    - {start: [38, 12, 2.3562], goal: [12, 38]}
  patrol: [[12, 12], [38, 12], [38, 38], [12, 38]]
