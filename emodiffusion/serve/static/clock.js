// The playback clock. With audio loaded, the <audio> element's currentTime IS the time (so the
// face follows what is heard, through pauses, seeks and stalls); without audio a wall clock
// stands in so an animation can still be played.

export class PlaybackClock {
  constructor(audio) {
    this.audio = audio;
    this.hasAudio = false;
    this.animationDuration = 0;
    this.offset = 0; // wall clock: the time when started or paused
    this.startedAt = null; // wall clock: performance.now() at play, null when paused
    audio.addEventListener("ended", () => this._dispatch());
  }

  setAudio(url) {
    this.pause();
    this.audio.src = url;
    this.hasAudio = true;
    this.audio.load();
    return new Promise((resolve, reject) => {
      const done = () => {
        cleanup();
        resolve();
      };
      const failed = () => {
        cleanup();
        reject(new Error(`the browser cannot play this audio (${this.audio.error?.message || "unsupported format"})`));
      };
      const cleanup = () => {
        this.audio.removeEventListener("loadedmetadata", done);
        this.audio.removeEventListener("error", failed);
      };
      this.audio.addEventListener("loadedmetadata", done);
      this.audio.addEventListener("error", failed);
    });
  }

  get audioDuration() {
    return this.hasAudio && Number.isFinite(this.audio.duration) ? this.audio.duration : 0;
  }

  // The length the slider spans: the longer of the audio and the animations.
  get duration() {
    return Math.max(this.audioDuration, this.animationDuration);
  }

  get playing() {
    return this.hasAudio ? !this.audio.paused && !this.audio.ended : this.startedAt !== null;
  }

  now() {
    if (this.hasAudio) return this.audio.currentTime;
    if (this.startedAt === null) return this.offset;
    const t = this.offset + (performance.now() - this.startedAt) / 1000;
    if (t >= this.animationDuration) {
      this.offset = this.animationDuration;
      this.startedAt = null;
      this._dispatch();
    }
    return Math.min(t, this.animationDuration);
  }

  async play() {
    if (this.hasAudio) {
      if (this.audio.ended || this.audio.currentTime >= this.audioDuration) this.audio.currentTime = 0;
      await this.audio.play();
    } else if (this.startedAt === null) {
      if (this.offset >= this.animationDuration) this.offset = 0;
      this.startedAt = performance.now();
    }
    this._dispatch();
  }

  pause() {
    if (this.hasAudio) this.audio.pause();
    else if (this.startedAt !== null) {
      this.offset = this.now();
      this.startedAt = null;
    }
    this._dispatch();
  }

  seek(t) {
    const target = Math.max(0, Math.min(t, this.hasAudio ? this.audioDuration : this.animationDuration));
    if (this.hasAudio) this.audio.currentTime = target;
    else {
      this.offset = target;
      if (this.startedAt !== null) this.startedAt = performance.now();
    }
    this._dispatch();
  }

  // Tell listeners (the play button) that playing/paused may have changed.
  _dispatch() {
    this.audio.dispatchEvent(new Event("clockchange"));
  }
}
