# The built-in twin cell: the demo cell (demo_cell.yaml) with a second ABB IRB 6640, R2,
# standing 2.91 m from R1 across machine M2, which both robots serve (capacity 1: one robot
# at a time), and R2's own bench M5. The robots' work envelopes overlap over M2: R1's
# transfer M4 -> M1 swings its arm past M3 and M2 (axis 1 turns 236 degrees through the
# front) while R2's M5 -> M2 reaches into M2, so the two cross there. A reconstruction for
# the chapter's future work (multi-robot cells), not measured data. Units: m, kg; degrees
# in rpy_deg.
name: Twin sand-core cell (the demo cell with a second IRB 6640 sharing M2)
robots:
  - {name: R1, model: irb6640, base: {xyz: [0.0, 0.0, 0.0]}}
  - {name: R2, model: irb6640, base: {xyz: [2.60, -1.30, 0.0], rpy_deg: [0, 0, 180.0]}}
tool:
  name: gripper
  # Flange frame: z out of the flange. The gripper hangs 0.50 m below the flange.
  tcp: {xyz: [0.0, 0.0, 0.50]}
  mass: 125.0            # 85 kg gripper + two sand cores of 20 kg
  com: [0.0, 0.0, 0.28]
  inertia: [[6.5, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 3.5]]
  geometry:
    - {name: adapter, cylinder: {radius: 0.13, length: 0.06, axis: z, pose: {xyz: [0, 0, 0.03]}}}
    - {name: frame, box: {size: [0.56, 0.30, 0.08], pose: {xyz: [0, 0, 0.10]}}}
    - {name: finger_a, box: {size: [0.04, 0.26, 0.36], pose: {xyz: [0.24, 0, 0.32]}}}
    - {name: finger_b, box: {size: [0.04, 0.26, 0.36], pose: {xyz: [-0.24, 0, 0.32]}}}
    - {name: sand_cores, box: {size: [0.40, 0.22, 0.24], pose: {xyz: [0, 0, 0.34]}}}
machines:
  - name: M1             # core shooter: the cores are picked from its output table
    pose: {xyz: [-0.805, -1.993, 0.0], rpy_deg: [0, 0, -22.0]}
    geometry:
      - {name: table, box: {size: [0.7, 0.6, 0.1], pose: {xyz: [0, 0, 0.8999999999999999]}}}
      - {name: body, box: {size: [1.3, 1.0, 0.9], pose: {xyz: [0, -0.85, 0.45]}}}
      - {name: shooting_head, box: {size: [0.9, 0.7, 0.9], pose: {xyz: [0, -0.75, 1.35]}}}
      - {name: table_stand, box: {size: [0.5, 0.4, 0.85], pose: {xyz: [0, 0, 0.425]}}}
  - name: M2             # core-setting station with a core-box hood on its M1 side
    pose: {xyz: [1.147, -1.638, 0.0], rpy_deg: [0, 0, 35.0]}
    geometry:
      - {name: table, box: {size: [0.7, 0.6, 0.1], pose: {xyz: [0, 0, 0.8999999999999999]}}}
      - {name: body, box: {size: [1.2, 1.0, 0.6], pose: {xyz: [0, -0.85, 0.3]}}}
      - {name: table_stand, box: {size: [0.5, 0.4, 0.85], pose: {xyz: [0, 0, 0.425]}}}
      - {name: hood, box: {size: [0.3, 0.8, 1.35], pose: {xyz: [-0.55, -0.60, 0.675]}}}
  - name: M5             # R2's core-finishing bench
    pose: {xyz: [3.30, -2.40, 0.0], rpy_deg: [0, 0, 33.7]}
    geometry:
      - {name: table, box: {size: [0.7, 0.6, 0.1], pose: {xyz: [0, 0, 0.9]}}}
      - {name: body, box: {size: [1.2, 0.8, 0.7], pose: {xyz: [0, -0.75, 0.35]}}}
      - {name: table_stand, box: {size: [0.5, 0.4, 0.85], pose: {xyz: [0, 0, 0.425]}}}
  - name: M3             # coating dip tank
    pose: {xyz: [2.019, 0.356, 0.0], rpy_deg: [0, 0, 100.0]}
    geometry:
      - {name: table, box: {size: [0.7, 0.6, 0.1], pose: {xyz: [0, 0, 1.0]}}}
      - {name: tank, box: {size: [1.4, 1.0, 0.9], pose: {xyz: [0, -0.9, 0.45]}}}
      - {name: table_stand, box: {size: [0.5, 0.4, 0.95], pose: {xyz: [0, 0, 0.475]}}}
  - name: M4             # drying-oven conveyor
    pose: {xyz: [-1.147, 1.638, 0.0], rpy_deg: [0, 0, 215.0]}
    geometry:
      - {name: table, box: {size: [0.7, 0.6, 0.1], pose: {xyz: [0, 0, 0.95]}}}
      - {name: conveyor, box: {size: [1.6, 0.7, 0.8], pose: {xyz: [0, -0.75, 0.4]}}}
      - {name: oven_mouth, box: {size: [1.0, 0.3, 1.6], pose: {xyz: [0, -1.25, 0.8]}}}
      - {name: table_stand, box: {size: [0.5, 0.4, 0.9], pose: {xyz: [0, 0, 0.45]}}}
stations:
  # The TCP at each machine's pick/place point, tool pointing down (flange z = -z), offset
  # by `approach` (the tool's stand-off, as the chapter offsets the machine locations).
  - {name: R1.M1, robot: R1, machine: M1, tcp: {xyz: [-0.805, -1.993, 0.950], rpy_deg: [0, 180, -112.0]}, approach: [0, 0, 0.05]}
  - {name: R1.M2, robot: R1, machine: M2, tcp: {xyz: [1.147, -1.638, 0.950], rpy_deg: [0, 180, -55.0]}, approach: [0, 0, 0.05]}
  - {name: R2.M2, robot: R2, machine: M2, tcp: {xyz: [1.147, -1.638, 0.950], rpy_deg: [0, 180, -55.0]}, approach: [0, 0, 0.05]}
  - {name: R1.M3, robot: R1, machine: M3, tcp: {xyz: [2.019, 0.356, 1.050], rpy_deg: [0, 180, 10.0]}, approach: [0, 0, 0.05]}
  - {name: R1.M4, robot: R1, machine: M4, tcp: {xyz: [-1.147, 1.638, 1.000], rpy_deg: [0, 180, 125.0]}, approach: [0, 0, 0.05]}
  - {name: R2.M5, robot: R2, machine: M5, tcp: {xyz: [3.30, -2.40, 0.950], rpy_deg: [0, 180, 123.7]}, approach: [0, 0, 0.05]}

collision:
  spacing: 0.03
  margin: 0.02
