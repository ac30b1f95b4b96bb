// The browser's camera: frames drawn to a canvas and posted as JPEG, the next one when the
// pipeline has taken the last (so a slow pipeline is never flooded).
(function () {
  "use strict";
  var token = document.currentScript.dataset.token;
  var status = document.getElementById("camera-status");
  var video = document.getElementById("camera");
  var canvas = document.createElement("canvas");
  var sent = 0;
  function next() {
    if (video.videoWidth === 0) { setTimeout(next, 50); return; }
    var scale = Math.min(1, 640 / video.videoWidth);
    canvas.width = Math.round(video.videoWidth * scale);
    canvas.height = Math.round(video.videoHeight * scale);
    canvas.getContext("2d").drawImage(video, 0, 0, canvas.width, canvas.height);
    canvas.toBlob(function (blob) {
      fetch("/frame", {method: "POST", body: blob,
                       headers: {"Content-Type": "image/jpeg", "X-Live-Token": token}})
        .then(function (r) { sent += 1; status.textContent = "camera: " + sent +
                             " frames sent" + (r.ok ? "" : " (" + r.status + ")");
                             if (r.status !== 410) { next(); } })
        .catch(function () { setTimeout(next, 500); });
    }, "image/jpeg", 0.85);
  }
  navigator.mediaDevices.getUserMedia({video: {width: 640, height: 480}, audio: false})
    .then(function (stream) { video.srcObject = stream; return video.play(); })
    .then(next)
    .catch(function (e) { status.textContent = "no camera: " + e.name; });
}());
