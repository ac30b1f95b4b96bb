# Expressions in *shape space*: the morph targets and joint angles (radians) of
# stimuli_gen/characters/face.py. Each character's key poses and ARKit setup poses in its own controllers
# are solved from these (`emostudy characters build`) and stored next to its rig.
# `_B` means both sides (_L and _R). Joints: jaw (open, rad), lidUpper (+ closes, − widens),
# lidLower (+ raises: squint), eyeYaw (+ looks to the character's left), eyePitch (+ up).

# The seven basic emotions, after the FACS prototypes (Ekman & Friesen): see docs/characters.md.
# `mouthOpen` goes with `jaw` as the rigs drive them (saturating at a jaw of ~0.13 rad).
emotions:
  neutral: {}
  anger:                      # AU4 brow lowerer, AU5 upper lid raiser, AU7 lid tightener,
    browDown_B: 1.0           # AU10 upper lip raiser + AU25 lips part (teeth bared), AU9 (slight)
    noseSneer_B: 0.4
    upperLipUp_B: 0.6
    lowerLipDown_B: 0.7
    stretch_B: 0.3
    frown_B: 0.4
    mouthOpen: 0.3
    jaw: 0.04
    lidUpper_B: -0.2
    lidLower_B: 0.3
  sadness:                    # AU1 inner brow raiser, AU4 (slight), AU15 lip corner depressor,
    browInnerUp_B: 1.0        # AU43-ish droop of the upper lid
    frown_B: 0.9
    press: 0.2
    lidUpper_B: 0.35
  fear:                       # AU1+2 brows up, AU4 (drawn together), AU5 upper lid raiser,
    browInnerUp_B: 1.0        # AU20 lip stretcher (corners back and down), AU16 + AU25
    browOuterUp_B: 0.4
    browDown_B: 0.3
    stretch_B: 1.0
    frown_B: 0.5
    lowerLipDown_B: 0.6
    mouthOpen: 0.5
    jaw: 0.05
    lidUpper_B: -0.55
  disgust:                    # AU9 nose wrinkler, AU10 upper lip raiser (stronger on one side),
    noseSneer_B: 1.0          # AU4 (slight), AU6 cheek raiser, AU15/16
    upperLipUp_L: 1.0
    upperLipUp_R: 0.7
    browDown_B: 0.5
    cheekRaise_B: 0.8
    frown_B: 0.6
    lowerLipDown_B: 0.4
    lidLower_B: 0.45
  happiness:                  # AU6 cheek raiser, AU12 lip corner puller, AU25 lips part
    smile_B: 1.0
    cheekRaise_B: 0.9
    mouthOpen: 0.6
    jaw: 0.08
    lidLower_B: 0.35
  surprise:                   # AU1+2 brows up, AU5 upper lid raiser, AU26/27 jaw drop (round)
    browInnerUp_B: 1.0
    browOuterUp_B: 1.0
    funnel: 0.5
    mouthOpen: 1.0
    jaw: 0.38
    lidUpper_B: -0.5

# The 52 ARKit blendshapes at weight 1, as our face shows them. This table drives the human
# actors' faces (weights × these, summed) and gives each character its ARKit setup poses (what
# a Faceware-style retargeter is handed). `{}`: no counterpart on these faces (documented).
arkit:
  eyeBlinkLeft: {lidUpper_L: 0.95}
  eyeLookDownLeft: {eyePitch_L: -0.3}
  eyeLookInLeft: {eyeYaw_L: -0.35}
  eyeLookOutLeft: {eyeYaw_L: 0.35}
  eyeLookUpLeft: {eyePitch_L: 0.3}
  eyeSquintLeft: {lidLower_L: 0.45}
  eyeWideLeft: {lidUpper_L: -0.5}
  eyeBlinkRight: {lidUpper_R: 0.95}
  eyeLookDownRight: {eyePitch_R: -0.3}
  eyeLookInRight: {eyeYaw_R: 0.35}
  eyeLookOutRight: {eyeYaw_R: -0.35}
  eyeLookUpRight: {eyePitch_R: 0.3}
  eyeSquintRight: {lidLower_R: 0.45}
  eyeWideRight: {lidUpper_R: -0.5}
  jawForward: {}
  jawLeft: {}
  jawRight: {}
  jawOpen: {jaw: 0.4, mouthOpen: 1.0}
  mouthClose: {press: 0.5}
  mouthFunnel: {funnel: 1.0}
  mouthPucker: {pucker: 1.0}
  mouthLeft: {stretch_L: 0.5, frown_R: 0.2}
  mouthRight: {stretch_R: 0.5, frown_L: 0.2}
  mouthSmileLeft: {smile_L: 1.0}
  mouthSmileRight: {smile_R: 1.0}
  mouthFrownLeft: {frown_L: 1.0}
  mouthFrownRight: {frown_R: 1.0}
  mouthDimpleLeft: {smile_L: 0.3, stretch_L: 0.3}
  mouthDimpleRight: {smile_R: 0.3, stretch_R: 0.3}
  mouthStretchLeft: {stretch_L: 1.0}
  mouthStretchRight: {stretch_R: 1.0}
  mouthRollLower: {press: 0.4}
  mouthRollUpper: {press: 0.4}
  mouthShrugLower: {press: 0.3, frown_B: 0.2}
  mouthShrugUpper: {upperLipUp_B: 0.3}
  mouthPressLeft: {press: 0.5}
  mouthPressRight: {press: 0.5}
  mouthLowerDownLeft: {lowerLipDown_L: 1.0}
  mouthLowerDownRight: {lowerLipDown_R: 1.0}
  mouthUpperUpLeft: {upperLipUp_L: 1.0}
  mouthUpperUpRight: {upperLipUp_R: 1.0}
  browDownLeft: {browDown_L: 1.0}
  browDownRight: {browDown_R: 1.0}
  browInnerUp: {browInnerUp_B: 1.0}
  browOuterUpLeft: {browOuterUp_L: 1.0}
  browOuterUpRight: {browOuterUp_R: 1.0}
  cheekPuff: {}
  cheekSquintLeft: {cheekRaise_L: 1.0}
  cheekSquintRight: {cheekRaise_R: 1.0}
  noseSneerLeft: {noseSneer_L: 1.0}
  noseSneerRight: {noseSneer_R: 1.0}
  tongueOut: {}

# Facial action units (FACS) as ARKit weights at full strength, and the emotions' prototypes
# in action units (after Ekman & Friesen's EMFACS): the apex of the human performances.
action_units:
  AU1: {browInnerUp: 1.0}                                       # inner brow raiser
  AU2: {browOuterUpLeft: 1.0, browOuterUpRight: 1.0}            # outer brow raiser
  AU4: {browDownLeft: 1.0, browDownRight: 1.0}                  # brow lowerer
  AU5: {eyeWideLeft: 1.0, eyeWideRight: 1.0}                    # upper lid raiser
  AU6: {cheekSquintLeft: 1.0, cheekSquintRight: 1.0, eyeSquintLeft: 0.3, eyeSquintRight: 0.3}
  AU7: {eyeSquintLeft: 1.0, eyeSquintRight: 1.0}                # lid tightener
  AU9: {noseSneerLeft: 1.0, noseSneerRight: 1.0}                # nose wrinkler
  AU10: {mouthUpperUpLeft: 1.0, mouthUpperUpRight: 1.0}         # upper lip raiser
  AU12: {mouthSmileLeft: 1.0, mouthSmileRight: 1.0}             # lip corner puller
  AU15: {mouthFrownLeft: 1.0, mouthFrownRight: 1.0}             # lip corner depressor
  AU16: {mouthLowerDownLeft: 1.0, mouthLowerDownRight: 1.0}     # lower lip depressor
  AU17: {mouthShrugLower: 1.0}                                  # chin raiser
  AU18: {mouthFunnel: 1.0}                                      # lip pucker (a round O)
  AU20: {mouthStretchLeft: 1.0, mouthStretchRight: 1.0}         # lip stretcher
  AU23: {mouthPressLeft: 0.6, mouthPressRight: 0.6}             # lip tightener
  AU25: {jawOpen: 0.15}                                         # lips part
  AU26: {jawOpen: 0.5}                                          # jaw drop
  AU43: {eyeBlinkLeft: 1.0, eyeBlinkRight: 1.0}                 # eyes closed
prototypes:
  neutral: {}
  anger: {AU4: 1.0, AU5: 0.4, AU7: 0.6, AU10: 0.6, AU16: 0.6, AU23: 0.3, AU25: 1.0, AU9: 0.3}
  sadness: {AU1: 1.0, AU4: 0.3, AU15: 0.9, AU17: 0.5, AU43: 0.35}
  fear: {AU1: 1.0, AU2: 0.5, AU4: 0.5, AU5: 0.9, AU20: 1.0, AU16: 0.5, AU15: 0.4, AU25: 1.0}
  disgust: {AU9: 1.0, AU10: 0.9, AU15: 0.6, AU16: 0.4, AU4: 0.5, AU6: 0.7}
  happiness: {AU6: 0.9, AU12: 1.0, AU25: 1.0}
  surprise: {AU1: 1.0, AU2: 1.0, AU5: 0.9, AU26: 1.0, AU18: 0.5}
