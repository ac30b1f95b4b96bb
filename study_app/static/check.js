// The device check: the window's size in CSS pixels, and whether one of the study's own
// clips plays here (decoded and advancing), within 10 s. The server decides what passes.
(function () {
  "use strict";
  var form = document.getElementById("check");
  var video = document.getElementById("check-video");
  var sent = false;

  function send(result) {
    if (sent) { return; }
    sent = true;
    form.elements.namedItem("width").value = Math.round(window.innerWidth);
    form.elements.namedItem("height").value = Math.round(window.innerHeight);
    form.elements.namedItem("video").value = result;
    var status = document.getElementById("check-status");
    status.textContent = status.dataset.done;
    form.submit();
  }

  if (form.dataset.video !== "true" || !video) { send("skipped"); return; }
  if (!video.canPlayType || video.canPlayType("video/mp4") === "") { send("unsupported"); return; }
  video.addEventListener("timeupdate", function () {
    if (video.currentTime > 0) { send("played"); }
  });
  video.addEventListener("error", function () { send("failed"); });
  var timer = setTimeout(function () { send("timeout"); }, 10000);
  var button = document.getElementById("play");

  function start() {
    var p = video.play();
    if (p && p.catch) {
      p.catch(function (err) {
        if (video.error) { send("failed"); return; }
        if (!err || err.name !== "NotAllowedError") { return; }   // the 10 s run on
        // The browser wants a tap first (as on the trials): the 10 s start at the tap.
        clearTimeout(timer);
        button.hidden = false;
        button.onclick = function () {
          button.hidden = true;
          timer = setTimeout(function () { send("timeout"); }, 10000);
          start();
        };
      });
    }
  }
  start();
}());
