# Collision scene of the two-iiwa cell (thesis 4.6.3): bases 0.7 m apart along y, same
# orientation. Only r1 avoids (rows: its links 3-7 against r2's links 2-7, 30 rows); r2 is
# only an obstacle (avoid: []). Links 0-2 of r1 and 0-1 of r2 stay near their bases, far from
# the common target midway (they cannot come within the cutoff of the other arm's rows).
robots:
  - name: r1
    urdf: ../../robots/iiwa14/iiwa14.urdf
    base_position: [0.0, 0.0, 0.0]
    exclude:
        - [iiwa_link_0, r2.iiwa_link_0]
        - [iiwa_link_0, r2.iiwa_link_1]
        - [iiwa_link_0, r2.iiwa_link_2]
        - [iiwa_link_0, r2.iiwa_link_3]
        - [iiwa_link_0, r2.iiwa_link_4]
        - [iiwa_link_0, r2.iiwa_link_5]
        - [iiwa_link_0, r2.iiwa_link_6]
        - [iiwa_link_0, r2.iiwa_link_7]
        - [iiwa_link_1, r2.iiwa_link_0]
        - [iiwa_link_1, r2.iiwa_link_1]
        - [iiwa_link_1, r2.iiwa_link_2]
        - [iiwa_link_1, r2.iiwa_link_3]
        - [iiwa_link_1, r2.iiwa_link_4]
        - [iiwa_link_1, r2.iiwa_link_5]
        - [iiwa_link_1, r2.iiwa_link_6]
        - [iiwa_link_1, r2.iiwa_link_7]
        - [iiwa_link_2, r2.iiwa_link_0]
        - [iiwa_link_2, r2.iiwa_link_1]
        - [iiwa_link_2, r2.iiwa_link_2]
        - [iiwa_link_2, r2.iiwa_link_3]
        - [iiwa_link_2, r2.iiwa_link_4]
        - [iiwa_link_2, r2.iiwa_link_5]
        - [iiwa_link_2, r2.iiwa_link_6]
        - [iiwa_link_2, r2.iiwa_link_7]
        - [iiwa_link_3, r2.iiwa_link_0]
        - [iiwa_link_3, r2.iiwa_link_1]
        - [iiwa_link_4, r2.iiwa_link_0]
        - [iiwa_link_4, r2.iiwa_link_1]
        - [iiwa_link_5, r2.iiwa_link_0]
        - [iiwa_link_5, r2.iiwa_link_1]
        - [iiwa_link_6, r2.iiwa_link_0]
        - [iiwa_link_6, r2.iiwa_link_1]
        - [iiwa_link_7, r2.iiwa_link_0]
        - [iiwa_link_7, r2.iiwa_link_1]
  - name: r2
    urdf: ../../robots/iiwa14/iiwa14.urdf
    base_position: [0.0, 0.7, 0.0]
    base_rpy: [0.0, 0.0, 0.0]
    avoid: []
cutoff: 0.3
broad_phase: true
