// One trial page: stimulus onset, keyboard answering, a submit that is acknowledged by the
// server before the next trial (preloaded meanwhile) is shown. Resends keep the same answer;
// the server stores a trial once, however often it is sent.
(function () {
  "use strict";
  var form = document.getElementById("answer");
  var statusEl = document.getElementById("status");
  var counter = document.getElementById("counter");
  var bar = document.getElementById("progress-bar");
  var figure = document.getElementById("stimulus");
  var videoError = document.getElementById("video-error");
  var playButton = document.getElementById("play");
  var instruction = document.getElementById("instruction");
  var questions = Array.prototype.slice.call(form.querySelectorAll("fieldset.question"));
  var trial = JSON.parse(document.getElementById("trial-data").textContent);
  var shownAt, onset, events, failed, busy = false, active = 0, preloaded = null;

  function field(name) { return form.elements.namedItem(name); }
  function since() { return Math.round(performance.now() - shownAt); }
  function markOnset() { if (onset === null) { onset = performance.now(); } }
  function log(what) { events.push(what + "@" + since()); }

  function fail(media) {
    failed = true;
    log("error:" + (media.error ? media.error.code : "load"));
    markOnset();  // RT then runs from the moment the failure was shown
    videoError.textContent = videoError.dataset[trial.kind === "video" ? "video" : "image"];
    videoError.hidden = false;
  }

  function attach(media) {
    figure.classList.add("shown");      // the stimulus is seen from now (app.css)
    shownAt = performance.now(); onset = null; events = []; failed = false;
    videoError.hidden = true; playButton.hidden = true; playButton.onclick = null;
    if (trial.kind === "video") {
      media.muted = true; media.playsInline = true;
      media.addEventListener("playing", function () {
        log("playing");
        if (onset === null) { field("video_started_ms").value = since(); }
        markOnset();
      });
      media.addEventListener("waiting", function () { log("stall"); });
      media.addEventListener("stalled", function () { log("stalled"); });
      media.addEventListener("ended", function () { log("ended"); });
      media.addEventListener("error", function () { if (!failed) { fail(media); } });
      // Only this starts a clip (no autoplay attribute): a clip that played before the
      // script listened would have no recorded start.
      log("play");
      if (media.error) { fail(media); return; }   // the preloaded copy failed already
      start(media);
    } else {
      var painted = function () {
        // Two frames after decoding: the image is on the screen.
        requestAnimationFrame(function () { requestAnimationFrame(markOnset); });
      };
      // An image that loaded, or failed, before the script came has fired its event.
      if (media.complete && media.naturalWidth) { painted(); }
      else if (media.complete && media.getAttribute("src")) { fail(media); return; }
      else { media.addEventListener("load", painted); }
      media.addEventListener("error", function () { fail(media); });
    }
  }

  function start(media) {
    var p = media.play();
    if (p && p.catch) {
      p.catch(function (err) {
        if (failed || media !== document.getElementById("media")) { return; }
        if (err && err.name === "NotAllowedError") {
          // The browser wants a tap first (iOS in Low Power Mode, a strict autoplay
          // setting): a button starts the clip, and RT runs from when it plays. (Checked
          // first: while its source is still being chosen a clip reads NETWORK_NO_SOURCE.)
          log("play-rejected");
          playButton.hidden = false;
          playButton.onclick = function () {
            playButton.hidden = true; log("tap");
            start(media);
          };
        } else if (media.error || media.networkState === 3) { fail(media); }  // NO_SOURCE
        else { log("play-rejected"); }
      });
    }
  }

  function preload(src) {
    preloaded = null;
    if (!src) { return; }
    var el;
    if (trial.kind === "video") {
      el = document.createElement("video");
      el.preload = "auto"; el.muted = true; el.setAttribute("playsinline", "");
      el.src = src; el.load();
    } else {
      el = new Image(); el.src = src;
    }
    preloaded = { src: src, el: el };
  }

  function highlight() {
    questions.forEach(function (q, i) { q.classList.toggle("active", i === active); });
  }

  function choose(qi, key) {
    var input = questions[qi].querySelector('input[data-key="' + key + '"]');
    if (!input) { return false; }
    input.checked = true;
    active = Math.min(qi + 1, questions.length - 1);
    highlight();
    return true;
  }

  function answered() {
    return questions.every(function (q) { return q.querySelector("input:checked"); });
  }

  function render(next) {
    trial = next;
    var old = document.getElementById("media");
    var el = preloaded && preloaded.src === next.src ? preloaded.el : null;
    if (!el) {
      el = document.createElement(next.kind === "video" ? "video" : "img");
      el.src = next.src;
    }
    el.id = "media"; el.width = next.width; el.height = next.height;
    if (next.kind === "video") { el.setAttribute("playsinline", ""); }
    else { el.alt = ""; }
    figure.replaceChild(el, old);
    form.reset();
    // Hidden inputs keep a value set by script across reset(): clear them.
    ["rt_ms", "video_started_ms", "playback_events"].forEach(function (n) { field(n).value = ""; });
    field("trial_index").value = next.index;
    field("playback_error").value = "false";
    counter.textContent = next.practice ? counter.dataset.practice :
      counter.dataset.trialOf.replace("{i}", next.index).replace("{n}", next.measured);
    bar.style.width = (100 * next.progress) + "%";
    // A catch trial's instruction (textContent: the protocol's text is not markup).
    instruction.hidden = !next.instruction;
    instruction.textContent = next.instruction ?
      instruction.dataset.label + ": " + next.instruction : "";
    active = 0; highlight();
    attach(el);
    preload(next.next_src);
  }

  function send(body, delay) {
    fetch(form.action, {
      method: "POST", body: body, credentials: "same-origin",
      headers: { "Accept": "application/json" }
    }).then(function (resp) {
      if (resp.status >= 500) { throw new Error("server " + resp.status); }
      return resp.json().then(function (data) {
        if (resp.status === 409) { window.location.reload(); return; }
        if (!resp.ok) { statusEl.textContent = data.error || ("error " + resp.status);
          busy = false; return; }
        statusEl.textContent = "";
        if (data.done) { window.location.assign(data.done_url); return; }
        busy = false;
        render(data.next);
      });
    }).catch(function () {
      // Offline, time-out or restart: resend the very same answer until it is stored.
      statusEl.textContent = statusEl.dataset.retrying;
      setTimeout(function () { send(body, Math.min(delay * 2, 8000)); }, delay);
    });
  }

  form.addEventListener("submit", function (ev) {
    ev.preventDefault();
    if (busy || !answered()) { return; }
    busy = true;
    field("rt_ms").value = Math.round(performance.now() - (onset === null ? shownAt : onset));
    if (onset === null) { log("no-onset"); }
    field("playback_events").value = events.join(";");
    field("playback_error").value = failed ? "true" : "false";
    statusEl.textContent = statusEl.dataset.saving;
    send(new URLSearchParams(new FormData(form)), 500);
  });

  form.addEventListener("change", function (ev) {
    var q = ev.target.closest("fieldset.question");
    if (q) { active = Math.min(questions.indexOf(q) + 1, questions.length - 1); highlight(); }
  });

  document.addEventListener("keydown", function (ev) {
    if (ev.altKey || ev.ctrlKey || ev.metaKey || busy) { return; }
    if (ev.key === "Enter") { ev.preventDefault(); form.requestSubmit(); return; }
    if (ev.key === "Backspace") { ev.preventDefault(); active = Math.max(active - 1, 0);
      highlight(); return; }
    if (/^[0-9]$/.test(ev.key)) {
      // A key the active question lacks (8 on a 1–7 scale) is ignored.
      if (choose(active, ev.key)) { ev.preventDefault(); }
    }
  });

  bar.style.width = (100 * trial.progress) + "%";
  highlight();
  attach(document.getElementById("media"));
  preload(trial.next_src);
}());
