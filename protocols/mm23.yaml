# The perceptual study of Pan et al., "Real-time Facial Animation for 3D Stylized Character
# with Emotion Dynamics", ACM MM 2023, section 5, as data. Schema: docs/contracts.md.
# The paper's characters (Mery, Bonnie, Ray, Malcolm) are commercial rigs we cannot ship;
# ours are original: nova (primary, female), tess (female), bruno (male), kip (male).
id: mm23
version: "1.0.0"
title: "Stylized character expressions: Faceware-style baseline vs Interpolation vs Blendshape"
languages: [en, zh]
expected_trials: 91          # 7 human + 21 primary + 63 secondary (paper 5.3)

factors:
  media:
    kind: between
    levels: [video, image]
    assignment: balanced
    labels:
      video: {en: Video, zh: 视频}
      image: {en: Image, zh: 图片}
  character:
    kind: within
    levels: [nova, tess, bruno, kip]
  emotion:
    kind: within
    levels: [neutral, anger, sadness, fear, disgust, happiness, surprise]
  method:
    kind: within
    levels: [baseline, interpolation, blendshape]
    labels:
      baseline: {en: Faceware-style baseline, zh: 基线（对应映射）}
      interpolation: {en: Interpolation, zh: 插值}
      blendshape: {en: Blendshape, zh: 混合形状}

stimulus_kind_by: media       # video participants see clips, image participants stills

# Each character is driven by one actor's recordings (paper 5.2: 2 male + 2 female actors).
characters:
  - {id: nova, role: primary, sex: female, actor: "02"}
  - {id: tess, role: secondary, sex: female, actor: "04"}
  - {id: bruno, role: secondary, sex: male, actor: "01"}
  - {id: kip, role: secondary, sex: male, actor: "03"}

trial_sets:
  - {id: human, role: human, characters: [human], methods: [human], emotions: all, actor: "02"}
  - {id: primary, role: primary, characters: [nova],
     methods: [baseline, interpolation, blendshape], emotions: all}
  - {id: secondary, role: secondary, characters: [tess, bruno, kip],
     methods: [baseline, interpolation, blendshape], emotions: all}

# One practice trial (paper 5.4), from an actor not used in the measured trials.
practice: {character: nova, method: blendshape, emotion: happiness, actor: "06"}

randomization:
  order: random
  no_immediate_repeat: null

assignment:
  factor: media
  method: balanced
  stale_after_minutes: 60

questions:
  - id: response_expression
    type: choice
    text:
      en: Which expression did the character depict?
      zh: 角色表现的是哪种表情？
    options:
      - {value: neutral, key: "1", label: {en: Neutral, zh: 中性}}
      - {value: anger, key: "2", label: {en: Anger, zh: 愤怒}}
      - {value: sadness, key: "3", label: {en: Sadness, zh: 悲伤}}
      - {value: fear, key: "4", label: {en: Fear, zh: 恐惧}}
      - {value: disgust, key: "5", label: {en: Disgust, zh: 厌恶}}
      - {value: happiness, key: "6", label: {en: Happiness, zh: 快乐}}
      - {value: surprise, key: "7", label: {en: Surprise, zh: 惊讶}}
      - {value: other, key: "8", label: {en: Other, zh: 其他}}
  - id: intensity
    type: scale
    min: 1
    max: 7
    text:
      en: How intense was the indicated emotion depicted by the character?
      zh: 角色所表现的情绪有多强烈？
    anchors:
      1: {en: Not at all, zh: 完全没有}
      7: {en: Extremely, zh: 极其强烈}
  - id: appeal
    type: scale
    min: 1
    max: 7
    text:
      en: How attractive was the character overall?
      zh: 角色整体上有多吸引人？
    anchors:
      1: {en: Not at all, zh: 完全没有}
      7: {en: Extremely, zh: 极其吸引人}

information_sheet:
  en: >-
    You are invited to take part in a study of how people perceive facial expressions of
    animated characters. You will see short clips or images of human actors and stylized 3D
    characters and answer three questions about each. It takes about 30 minutes. Your answers
    are stored under a random code, not your name, and you may stop at any time.
  zh: >-
    我们邀请您参加一项关于人们如何感知动画角色面部表情的研究。您将观看真人演员和风格化三维角色的短视频或图片，
    并针对每个刺激回答三个问题。整个过程约需30分钟。您的回答以随机编码而非姓名保存，您可以随时退出。

consent:
  version: "2023-05-v1"
  text:
    en: >-
      I have read the information sheet, I agree to take part, and I understand that I can
      withdraw at any time without giving a reason.
    zh: 我已阅读研究说明，同意参加本研究，并了解我可以随时无需理由地退出。

instructions:
  en: >-
    Each screen shows one face. Watch it, then choose the expression it depicts and rate its
    intensity and how attractive the character is. Keys 1–8 choose the expression; the
    intensity and attractiveness scales also take keys. First comes one practice trial.
  zh: 每个页面展示一张面孔。请观看后选择其表现的表情，并评价强度和角色的吸引力。数字键1–8可选择表情。首先是一次练习。

analysis:
  measures:
    recognition: {kind: match, column: response_expression, target: emotion, label: Recognition}
    intensity: {kind: rating, column: intensity, label: Intensity}
    appeal: {kind: rating, column: appeal, label: Appeal}
  anovas:
    # Paper 5.5: separate RM ANOVAs for video and image, within character(4) x emotion(7) x method(3).
    - id: per_media
      title: Repeated-measures ANOVA per media (as the paper)
      roles: [primary, secondary]
      split_by: [media]
      within: [method, character, emotion]
    # Our addition: media as a between factor in one mixed ANOVA.
    - id: mixed
      title: Mixed ANOVA with media between subjects
      roles: [primary, secondary]
      within: [method, character, emotion]
      between: [media]
  correction: auto            # GG where Mauchly p < .05 or not testable, marked with *
  ss_type: 3
  alpha: 0.05
  posthoc: {adjust: bonferroni, effects: [method]}
  confusion_by: [media, method]
  figure_x: character
  figure_hue: method
