# The mixed 60 s command script of issue 14 (`cwi sim2sim --commands`, `cwi demo`): stand, look
# around, walk forward at 0.3-0.5 m/s, turn both ways, lower the base to 0.72 m and back, step
# backwards and sideways, stand. Keyframes are interpolated linearly (a repeated value holds it); a
# field left out keeps its last value. Oli stands at a base height of 0.883 m (`cwi robots show oli`).
- {t: 0.0, v_x: 0.0, v_y: 0.0, yaw_rate: 0.0, height: 0.88, neck: [0.0, 0.0], hands: nominal}
- {t: 3.0, neck: [0.0, 0.0]}
- {t: 5.0, neck: [0.5, 0.2]}
- {t: 7.0, neck: [-0.5, -0.2]}
- {t: 9.0, neck: [0.0, 0.0], v_x: 0.0}
- {t: 11.0, v_x: 0.3}
- {t: 16.0, v_x: 0.5}
- {t: 22.0, v_x: 0.5, yaw_rate: 0.0}
- {t: 23.0, v_x: 0.3, yaw_rate: 0.5}
- {t: 26.0, yaw_rate: 0.5}
- {t: 27.0, yaw_rate: -0.5}
- {t: 30.0, v_x: 0.3, yaw_rate: -0.5}
- {t: 32.0, v_x: 0.0, yaw_rate: 0.0, height: 0.88}
- {t: 36.0, height: 0.72}
- {t: 40.0, height: 0.72}
- {t: 44.0, height: 0.88, v_x: 0.0}
- {t: 45.0, v_x: -0.3}
- {t: 49.0, v_x: -0.3, v_y: 0.0}
- {t: 50.0, v_x: 0.0, v_y: 0.3}
- {t: 53.0, v_y: 0.3}
- {t: 54.0, v_y: -0.3}
- {t: 57.0, v_y: -0.3}
- {t: 58.0, v_x: 0.0, v_y: 0.0, yaw_rate: 0.0, height: 0.88}
- {t: 60.0}
