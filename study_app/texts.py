"""The interface's own words in each language (the study's texts live in the protocol)."""

from __future__ import annotations

UI: dict[str, dict[str, str]] = {
    "en": {
        "welcome_title": "Welcome",
        "welcome_body": "Thank you for your interest in this study.",
        "start": "Start",
        "continue_session": "Continue where you left off",
        "info_title": "Information sheet",
        "next": "Next",
        "consent_title": "Consent",
        "agree": "I agree",
        "decline": "I do not agree",
        "declined_title": "Thank you",
        "declined_body": "You chose not to take part. Nothing about you was stored. "
        "You may close this window.",
        "instructions_title": "Instructions",
        "begin_practice": "Begin the practice trial",
        "practice": "Practice trial — not scored",
        "trial_of": "Trial {i} of {n}",
        "submit": "Submit (Enter)",
        "saving": "Saving…",
        "retrying": "Connection problem — retrying, your answer is kept…",
        "keys_hint": "Keys: 1–8 expression, then 1–7 intensity, then 1–7 attractiveness; "
        "Backspace goes back; Enter submits.",
        "video_error": "This video could not be played. Please answer as best you can; the "
        "trial is marked for the experimenter.",
        "image_error": "This image could not be shown. Please answer as best you can; the "
        "trial is marked for the experimenter.",
        "play": "▶ Play the video",
        "done_title": "Thank you!",
        "done_body": "You have completed the study. Your completion code is:",
        "closed_title": "The study is not open",
        "closed_body": "Sessions cannot start yet. Please tell the experimenter.",
        "withdrawn_body": "This session was withdrawn by the experimenter.",
        "taken_part": "You have taken part in this study already, or started it in another "
        "browser: each person takes part once. Go on in the browser where you started.",
        "other_session": "This browser holds another participant's session: open the "
        "study's link in a new private window.",
        "error_title": "Something went wrong",
        "check_title": "Checking your browser",
        "check_body": "One moment: we check that your window is large enough and that "
        "videos play here.",
        "check_done": "Done, continuing…",
        "screened_title": "Thank you",
        "screened_body": "This study cannot continue on this device or session, as its "
        "checks require. You may close this window.",
        "attention": "Attention check",
        "language": "中文",
    },
    "zh": {
        "welcome_title": "欢迎",
        "welcome_body": "感谢您对本研究的关注。",
        "start": "开始",
        "continue_session": "从上次中断处继续",
        "info_title": "研究说明",
        "next": "下一步",
        "consent_title": "知情同意",
        "agree": "我同意",
        "decline": "我不同意",
        "declined_title": "谢谢",
        "declined_body": "您选择不参加本研究。我们没有保存任何关于您的信息。您可以关闭此窗口。",
        "instructions_title": "说明",
        "begin_practice": "开始练习",
        "practice": "练习（不计分）",
        "trial_of": "第 {i} 题，共 {n} 题",
        "submit": "提交（回车）",
        "saving": "正在保存…",
        "retrying": "连接出现问题，正在重试，您的回答已保留…",
        "keys_hint": "按键：1–8 选择表情，然后 1–7 选择强度，再 1–7 选择吸引力；"
        "退格键返回；回车提交。",
        "video_error": "该视频无法播放。请尽量作答；此题会被标记给实验人员。",
        "image_error": "该图片无法显示。请尽量作答；此题会被标记给实验人员。",
        "play": "▶ 播放视频",
        "done_title": "谢谢！",
        "done_body": "您已完成本研究。您的完成码是：",
        "closed_title": "研究尚未开放",
        "closed_body": "目前无法开始。请告知实验人员。",
        "withdrawn_body": "该会话已被实验人员撤回。",
        "taken_part": "您已参加过本研究，或已在另一个浏览器中开始：每人只参加一次。"
        "请在开始时使用的浏览器中继续。",
        "other_session": "此浏览器中是另一位参与者的会话：请在新的隐私窗口中打开研究链接。",
        "error_title": "出错了",
        "check_title": "正在检查您的浏览器",
        "check_body": "请稍候：我们正在检查窗口是否足够大，以及视频能否播放。",
        "check_done": "完成，正在继续…",
        "screened_title": "谢谢",
        "screened_body": "根据本研究的检查要求，本研究无法在此设备或会话中继续。您可以关闭此窗口。",
        "attention": "注意力检查",
        "language": "English",
    },
}


def ui(lang: str) -> dict[str, str]:
    return UI.get(lang, UI["en"])
