# The four stylized characters (original designs) and the four human actors.
# `face`: stimuli_gen.characters.face.FaceParams. `rig`: controllers with their range and what they
# drive; a drive is `shape: [[x, y], ...]`, a piecewise-linear curve from controller value x
# to shape value y (a weight in 0..1, or radians for a joint). `_B` drives both sides.
# Correctives: `[controller, controller, shape, gain]` adds gain × product.

characters:
  nova:                       # primary, female: 35 controllers, sliders 0..1 (a few -1..1)
    role: primary
    sex: female
    face: {head: [1.0, 1.15, 0.95], hair_style: bob}
    rig:
      brow_inner_up_L: {range: [0, 1], drives: {browInnerUp_L: [[0, 0], [0.5, 0.35], [1, 1]]}}
      brow_inner_up_R: {range: [0, 1], drives: {browInnerUp_R: [[0, 0], [0.5, 0.35], [1, 1]]}}
      brow_outer_up_L: {range: [0, 1], drives: {browOuterUp_L: [[0, 0], [1, 1]]}}
      brow_outer_up_R: {range: [0, 1], drives: {browOuterUp_R: [[0, 0], [1, 1]]}}
      brow_down_L: {range: [0, 1], drives: {browDown_L: [[0, 0], [0.6, 0.8], [1, 1]]}}
      brow_down_R: {range: [0, 1], drives: {browDown_R: [[0, 0], [0.6, 0.8], [1, 1]]}}
      lid_close_L: {range: [0, 1], drives: {lidUpper_L: [[0, 0], [0.7, 0.5], [1, 0.95]]}}
      lid_close_R: {range: [0, 1], drives: {lidUpper_R: [[0, 0], [0.7, 0.5], [1, 0.95]]}}
      lid_wide_L: {range: [0, 1], drives: {lidUpper_L: [[0, 0], [1, -0.55]]}}
      lid_wide_R: {range: [0, 1], drives: {lidUpper_R: [[0, 0], [1, -0.55]]}}
      squint_L: {range: [0, 1], drives: {lidLower_L: [[0, 0], [1, 0.45]], cheekRaise_L: [[0, 0], [1, 0.25]]}}
      squint_R: {range: [0, 1], drives: {lidLower_R: [[0, 0], [1, 0.45]], cheekRaise_R: [[0, 0], [1, 0.25]]}}
      cheek_L: {range: [0, 1], drives: {cheekRaise_L: [[0, 0], [1, 1]]}}
      cheek_R: {range: [0, 1], drives: {cheekRaise_R: [[0, 0], [1, 1]]}}
      sneer_L: {range: [0, 1], drives: {noseSneer_L: [[0, 0], [1, 1]], upperLipUp_L: [[0, 0], [1, 0.3]]}}
      sneer_R: {range: [0, 1], drives: {noseSneer_R: [[0, 0], [1, 1]], upperLipUp_R: [[0, 0], [1, 0.3]]}}
      smile_L: {range: [0, 1], drives: {smile_L: [[0, 0], [0.4, 0.6], [1, 1]]}}
      smile_R: {range: [0, 1], drives: {smile_R: [[0, 0], [0.4, 0.6], [1, 1]]}}
      frown_L: {range: [0, 1], drives: {frown_L: [[0, 0], [1, 1]]}}
      frown_R: {range: [0, 1], drives: {frown_R: [[0, 0], [1, 1]]}}
      stretch_L: {range: [0, 1], drives: {stretch_L: [[0, 0], [1, 1]]}}
      stretch_R: {range: [0, 1], drives: {stretch_R: [[0, 0], [1, 1]]}}
      upper_lip_L: {range: [0, 1], drives: {upperLipUp_L: [[0, 0], [1, 1]]}}
      upper_lip_R: {range: [0, 1], drives: {upperLipUp_R: [[0, 0], [1, 1]]}}
      lower_lip_L: {range: [0, 1], drives: {lowerLipDown_L: [[0, 0], [1, 1]]}}
      lower_lip_R: {range: [0, 1], drives: {lowerLipDown_R: [[0, 0], [1, 1]]}}
      pucker: {range: [0, 1], drives: {pucker: [[0, 0], [1, 1]]}}
      funnel: {range: [0, 1], drives: {funnel: [[0, 0], [1, 1]]}}
      press: {range: [0, 1], drives: {press: [[0, 0], [1, 1]]}}
      jaw_open: {range: [0, 1], drives: {jaw: [[0, 0], [1, 0.42]], mouthOpen: [[0, 0], [0.3, 1], [1, 1]]}}
      eye_h: {range: [-1, 1], drives: {eyeYaw_B: [[-1, -0.35], [1, 0.35]]}}
      eye_v: {range: [-1, 1], drives: {eyePitch_B: [[-1, -0.3], [1, 0.3]]}}
      head_turn: {range: [-1, 1], drives: {headYaw: [[-1, -0.3], [1, 0.3]]}}
      head_nod: {range: [-1, 1], drives: {headPitch: [[-1, -0.2], [1, 0.2]]}}
      head_tilt: {range: [-1, 1], drives: {headRoll: [[-1, -0.15], [1, 0.15]]}}
    correctives:
      - [smile_L, jaw_open, stretch_L, 0.25]
      - [smile_R, jaw_open, stretch_R, 0.25]
  tess:                       # secondary, female: 14 combined controllers, -1..1
    role: secondary
    sex: female
    face: {head: [0.95, 1.2, 0.95], skin: [0.87, 0.66, 0.50], hair: [0.12, 0.10, 0.10],
           iris: [0.35, 0.22, 0.10], hair_style: bun, eye_radius: 0.22, mouth_width: 0.27,
           lips: [0.70, 0.30, 0.35]}
    rig:
      brow_L: {range: [-1, 1], drives: {browDown_L: [[-1, 1], [0, 0], [1, 0]], browOuterUp_L: [[-1, 0], [0, 0], [1, 1]], browInnerUp_L: [[-1, 0], [0, 0], [1, 0.5]]}}
      brow_R: {range: [-1, 1], drives: {browDown_R: [[-1, 1], [0, 0], [1, 0]], browOuterUp_R: [[-1, 0], [0, 0], [1, 1]], browInnerUp_R: [[-1, 0], [0, 0], [1, 0.5]]}}
      brow_worry: {range: [-1, 1], drives: {browInnerUp_B: [[-1, 0], [0, 0], [1, 1]], browDown_B: [[-1, 0.6], [0, 0], [1, 0]]}}
      eye_L: {range: [-1, 1], drives: {lidUpper_L: [[-1, 0.95], [0, 0], [1, -0.55]]}}
      eye_R: {range: [-1, 1], drives: {lidUpper_R: [[-1, 0.95], [0, 0], [1, -0.55]]}}
      mouth_L: {range: [-1, 1], drives: {frown_L: [[-1, 1], [0, 0], [1, 0]], smile_L: [[-1, 0], [0, 0], [0.5, 0.7], [1, 1]]}}
      mouth_R: {range: [-1, 1], drives: {frown_R: [[-1, 1], [0, 0], [1, 0]], smile_R: [[-1, 0], [0, 0], [0.5, 0.7], [1, 1]]}}
      mouth_shape: {range: [-1, 1], drives: {pucker: [[-1, 1], [0, 0], [1, 0]], stretch_B: [[-1, 0], [0, 0], [1, 1]]}}
      lip_curl: {range: [-1, 1], drives: {press: [[-1, 1], [0, 0], [1, 0]], upperLipUp_B: [[-1, 0], [0, 0], [1, 0.8]], lowerLipDown_B: [[-1, 0], [0, 0], [1, 0.6]]}}
      jaw: {range: [0, 1], drives: {jaw: [[0, 0], [1, 0.42]], mouthOpen: [[0, 0], [0.25, 1], [1, 1]], funnel: [[0, 0], [0.5, 0], [1, 0.3]]}}
      sneer: {range: [0, 1], drives: {noseSneer_B: [[0, 0], [1, 1]], upperLipUp_B: [[0, 0], [1, 0.4]]}}
      cheeks: {range: [0, 1], drives: {cheekRaise_B: [[0, 0], [1, 1]], lidLower_B: [[0, 0], [1, 0.35]]}}
      look_h: {range: [-1, 1], drives: {eyeYaw_B: [[-1, -0.35], [1, 0.35]]}}
      look_v: {range: [-1, 1], drives: {eyePitch_B: [[-1, -0.3], [1, 0.3]]}}
  bruno:                      # secondary, male: 18 sliders, 0..10 (one -10..10)
    role: secondary
    sex: male
    face: {head: [1.08, 1.1, 1.0], jaw_width: 0.97, skin: [0.70, 0.50, 0.38],
           hair: [0.15, 0.12, 0.10], iris: [0.30, 0.20, 0.10], hair_style: short,
           eye_radius: 0.19, eye_spacing: 0.38, brow_thickness: 0.07, nose: [0.14, 0.15, 0.15],
           mouth_width: 0.33, lips: [0.60, 0.35, 0.32]}
    rig:
      brows_up: {range: [0, 10], drives: {browInnerUp_B: [[0, 0], [10, 1]], browOuterUp_B: [[0, 0], [10, 1]]}}
      brows_down: {range: [0, 10], drives: {browDown_B: [[0, 0], [5, 0.7], [10, 1]]}}
      brows_worry: {range: [0, 10], drives: {browInnerUp_B: [[0, 0], [10, 1]]}}
      lids_closed: {range: [0, 10], drives: {lidUpper_B: [[0, 0], [10, 0.95]]}}
      lids_wide: {range: [0, 10], drives: {lidUpper_B: [[0, 0], [10, -0.55]]}}
      squint: {range: [0, 10], drives: {lidLower_B: [[0, 0], [10, 0.45]], cheekRaise_B: [[0, 0], [10, 0.4]]}}
      smile_l: {range: [0, 10], drives: {smile_L: [[0, 0], [10, 1]]}}
      smile_r: {range: [0, 10], drives: {smile_R: [[0, 0], [10, 1]]}}
      frown: {range: [0, 10], drives: {frown_B: [[0, 0], [10, 1]]}}
      sneer: {range: [0, 10], drives: {noseSneer_B: [[0, 0], [10, 1]], upperLipUp_B: [[0, 0], [10, 0.5]]}}
      lip_up: {range: [0, 10], drives: {upperLipUp_B: [[0, 0], [10, 1]]}}
      lip_down: {range: [0, 10], drives: {lowerLipDown_B: [[0, 0], [10, 1]]}}
      mouth_wide: {range: [0, 10], drives: {stretch_B: [[0, 0], [10, 1]]}}
      mouth_narrow: {range: [0, 10], drives: {pucker: [[0, 0], [10, 1]]}}
      mouth_o: {range: [0, 10], drives: {funnel: [[0, 0], [10, 1]]}}
      lips_tight: {range: [0, 10], drives: {press: [[0, 0], [10, 1]]}}
      jaw_open: {range: [0, 10], drives: {jaw: [[0, 0], [10, 0.42]], mouthOpen: [[0, 0], [3, 1], [10, 1]]}}
      head_turn: {range: [-10, 10], drives: {headYaw: [[-10, -0.3], [10, 0.3]]}}
  kip:                        # secondary, male: 21 controllers, mixed 0..1 and -1..1
    role: secondary
    sex: male
    face: {head: [1.0, 1.05, 0.95], skin: [0.99, 0.86, 0.76], hair: [0.20, 0.55, 0.35],
           iris: [0.30, 0.60, 0.30], hair_style: beanie, eye_radius: 0.27, eye_spacing: 0.34,
           nose: [0.12, 0.10, 0.12], mouth_width: 0.26}
    rig:
      brow_raise_L: {range: [0, 1], drives: {browInnerUp_L: [[0, 0], [1, 0.8]], browOuterUp_L: [[0, 0], [1, 1]]}}
      brow_raise_R: {range: [0, 1], drives: {browInnerUp_R: [[0, 0], [1, 0.8]], browOuterUp_R: [[0, 0], [1, 1]]}}
      brow_lower_L: {range: [0, 1], drives: {browDown_L: [[0, 0], [1, 1]]}}
      brow_lower_R: {range: [0, 1], drives: {browDown_R: [[0, 0], [1, 1]]}}
      brow_in: {range: [0, 1], drives: {browInnerUp_B: [[0, 0], [0.5, 0.2], [1, 1]]}}
      blink_L: {range: [0, 1], drives: {lidUpper_L: [[0, 0], [1, 0.95]]}}
      blink_R: {range: [0, 1], drives: {lidUpper_R: [[0, 0], [1, 0.95]]}}
      eyes_wide: {range: [0, 1], drives: {lidUpper_B: [[0, 0], [1, -0.55]]}}
      squint_L: {range: [0, 1], drives: {lidLower_L: [[0, 0], [1, 0.45]]}}
      squint_R: {range: [0, 1], drives: {lidLower_R: [[0, 0], [1, 0.45]]}}
      smile: {range: [-1, 1], drives: {frown_B: [[-1, 1], [0, 0], [1, 0]], smile_B: [[-1, 0], [0, 0], [1, 1]]}}
      smile_side: {range: [-1, 1], drives: {smile_R: [[-1, 0.6], [0, 0], [1, 0]], smile_L: [[-1, 0], [0, 0], [1, 0.6]]}}
      cheeks: {range: [0, 1], drives: {cheekRaise_B: [[0, 0], [1, 1]]}}
      nose: {range: [0, 1], drives: {noseSneer_B: [[0, 0], [1, 1]]}}
      upper_lip: {range: [0, 1], drives: {upperLipUp_B: [[0, 0], [1, 1]]}}
      lower_lip: {range: [0, 1], drives: {lowerLipDown_B: [[0, 0], [1, 1]]}}
      mouth_wide: {range: [-1, 1], drives: {pucker: [[-1, 1], [0, 0], [1, 0]], stretch_B: [[-1, 0], [0, 0], [1, 1]]}}
      oo: {range: [0, 1], drives: {funnel: [[0, 0], [1, 1]]}}
      tight: {range: [0, 1], drives: {press: [[0, 0], [1, 1]]}}
      jaw: {range: [0, 1], drives: {jaw: [[0, 0], [1, 0.42]], mouthOpen: [[0, 0], [0.3, 1], [1, 1]]}}
      head_nod: {range: [-1, 1], drives: {headPitch: [[-1, -0.2], [1, 0.2]]}}
    correctives:
      - [smile, jaw, stretch_L, 0.2]
      - [smile, jaw, stretch_R, 0.2]

# The human actors (stand-ins for RAVDESS' actors; odd ids male): driven by the 52 ARKit
# weights through the `arkit` table of expressions.yaml. Plainer proportions, no hats.
actors:
  "01": {sex: male, face: {head: [0.98, 1.18, 0.95], jaw_width: 0.95, skin: [0.82, 0.64, 0.52], hair: [0.18, 0.13, 0.10], iris: [0.28, 0.20, 0.12], hair_style: short, eye_radius: 0.15, eye_spacing: 0.34, brow_thickness: 0.06, nose: [0.13, 0.19, 0.16], mouth_width: 0.3, lips: [0.68, 0.45, 0.42]}}
  "02": {sex: female, face: {head: [0.92, 1.2, 0.92], jaw_width: 0.85, skin: [0.93, 0.76, 0.65], hair: [0.45, 0.30, 0.16], iris: [0.25, 0.40, 0.55], hair_style: bob, eye_radius: 0.15, eye_spacing: 0.32, nose: [0.10, 0.16, 0.13], mouth_width: 0.26, lips: [0.78, 0.42, 0.45]}}
  "03": {sex: male, face: {head: [1.02, 1.15, 0.97], jaw_width: 0.98, skin: [0.55, 0.38, 0.28], hair: [0.08, 0.07, 0.07], iris: [0.20, 0.13, 0.08], hair_style: short, eye_radius: 0.15, eye_spacing: 0.35, brow_thickness: 0.065, nose: [0.15, 0.18, 0.17], mouth_width: 0.32, lips: [0.45, 0.28, 0.26]}}
  "04": {sex: female, face: {head: [0.93, 1.18, 0.92], jaw_width: 0.86, skin: [0.86, 0.70, 0.55], hair: [0.10, 0.08, 0.08], iris: [0.22, 0.15, 0.10], hair_style: bun, eye_radius: 0.15, eye_spacing: 0.32, nose: [0.10, 0.15, 0.13], mouth_width: 0.27, lips: [0.70, 0.38, 0.40]}}
