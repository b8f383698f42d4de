# A two-pier girder bridge along world x, with the dimensions of sim/world's default bridge
# (deck on four girders, two piers with caps, two abutments, a stream under the middle span).
# Structure format: docs/interfaces.md.
name: example-two-pier-bridge
anchor: {lat_deg: 40.8194, lon_deg: -73.9499, alt_m: 20.0}
ground_z_m: 0.0
water:
  z_m: -0.3
  footprint:
  - [5.8, -40]
  - [10.2, -40]
  - [10.2, 50]
  - [5.8, 50]
elements:
- name: deck
  kind: deck
  footprint:
  - [-3, 6]
  - [19, 6]
  - [19, 12]
  - [-3, 12]
  base_z_m: 6.5
  top_z_m: 6.75
- name: girder1
  kind: girder
  footprint:
  - [-3, 6.6]
  - [19, 6.6]
  - [19, 7.0]
  - [-3, 7.0]
  base_z_m: 5.8
  top_z_m: 6.5
- name: girder2
  kind: girder
  footprint:
  - [-3, 8.0667]
  - [19, 8.0667]
  - [19, 8.4667]
  - [-3, 8.4667]
  base_z_m: 5.8
  top_z_m: 6.5
- name: girder3
  kind: girder
  footprint:
  - [-3, 9.5333]
  - [19, 9.5333]
  - [19, 9.9333]
  - [-3, 9.9333]
  base_z_m: 5.8
  top_z_m: 6.5
- name: girder4
  kind: girder
  footprint:
  - [-3, 11.0]
  - [19, 11.0]
  - [19, 11.4]
  - [-3, 11.4]
  base_z_m: 5.8
  top_z_m: 6.5
- name: pier1
  kind: pier
  footprint:
  - [3.8833, 7.2]
  - [4.7833, 7.2]
  - [4.7833, 10.8]
  - [3.8833, 10.8]
  base_z_m: 0.0
  top_z_m: 5.0
- name: pier1_cap
  kind: pier_cap
  footprint:
  - [3.7333, 6.2]
  - [4.9333, 6.2]
  - [4.9333, 11.8]
  - [3.7333, 11.8]
  base_z_m: 5.0
  top_z_m: 5.8
- name: pier2
  kind: pier
  footprint:
  - [11.2167, 7.2]
  - [12.1167, 7.2]
  - [12.1167, 10.8]
  - [11.2167, 10.8]
  base_z_m: 0.0
  top_z_m: 5.0
- name: pier2_cap
  kind: pier_cap
  footprint:
  - [11.0667, 6.2]
  - [12.2667, 6.2]
  - [12.2667, 11.8]
  - [11.0667, 11.8]
  base_z_m: 5.0
  top_z_m: 5.8
- name: abutment_west
  kind: abutment
  footprint:
  - [-4.5, 5.5]
  - [-3, 5.5]
  - [-3, 12.5]
  - [-4.5, 12.5]
  base_z_m: 0.0
  top_z_m: 6.75
- name: abutment_east
  kind: abutment
  footprint:
  - [19, 5.5]
  - [20.5, 5.5]
  - [20.5, 12.5]
  - [19, 12.5]
  base_z_m: 0.0
  top_z_m: 6.75
