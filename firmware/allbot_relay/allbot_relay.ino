// cpgjax ALLBOT relay: receives servo commands from the host over serial (firmware/PROTOCOL.md) and drives
// the VR408's eight servos. Arduino Mega 2560.
//
// * Servo pulses come from Timer1 (free running, 0.5 us ticks): the eight servos are pulsed one after the
//   other in 2.5 ms slots, so each gets a pulse every 20 ms (the Servo library's scheme, no library needed).
// * Every commanded angle is clamped to its joint limits, then moved toward at most SLEW_DEG_S (one step per
//   20 ms servo frame), then flipped and offset as the ALLBOT library does (written = 180 - a for a flipped
//   servo, plus the offset) and turned into a pulse width (544 us at 0 deg .. 2400 us at 180 deg).
// * Frame lock: the servo frame follows the host's frames, so that each SET_ANGLES lands in the middle of a
//   servo frame (10 ms before the frame's update) and none races a frame boundary. The first SET_ANGLES of a
//   stream restarts the servo frame at once (after the pulse being sent, never cutting one); from then on
//   each frame is stretched or shrunk by a fraction of the phase error (-80 us .. +1 ms per frame), and a
//   second frame in a row that lands late (within 4 ms of the update) stretches the frame to re-centre it (one
//   late frame alone is a host hiccup and gets the fraction). Host rates other than one frame per servo frame
//   leave the frames as they are.
// * Watchdog: while streaming, no valid frame for WATCHDOG_MS -> every servo moves to neutral (45 deg) and an
//   EVENT is sent; the next SET_ANGLES resumes. STOP moves to neutral and holds until the next HELLO.
// * The receiver resynchronises after garbage and never acts on a frame with a bad type, length or CRC;
//   each dropped candidate frame is answered with a NACK, and dropped bytes are counted (ACK, STATUS).
//
// config.h and protocol.h are generated from cpgjax (python -m cpgjax.robot.firmware).
#include <Arduino.h>
#include <util/crc16.h>
#ifdef RELAY_CONFIG
#include RELAY_CONFIG  // a test build's configuration (make RELAY_CONFIG=/path/config.h OBJDIR=...)
#else
#include "config.h"
#endif
#include "protocol.h"

// ------------------------------------------------------------------ servo pulses (Timer1 compare A ISR)
static volatile uint8_t *servo_port[N_SERVOS];
static uint8_t servo_mask[N_SERVOS];
static volatile uint16_t pulse_ticks[N_SERVOS];  // 0.5 us ticks, written by the main loop
static volatile uint8_t frame_tick = 0;           // set at the update that ends every 20 ms servo frame
static volatile uint16_t tick_at = 0;             // Timer1 count of the latest update
static volatile int16_t frame_extra = 0;          // ticks added to (or taken from) the next frame, once
static volatile uint8_t restart = 0;              // frame lock: end this frame after the current pulse
static volatile uint16_t restart_at = 0;          //   and start the next one at this Timer1 count
static uint8_t slot = 0, pin_high = 0;
static uint16_t slot_pulse = 0;

#define SLOT_TICKS (SLOT_US * 2)
#define FRAME_TICKS ((int32_t)SLOT_TICKS * N_SERVOS)  // 40000: int32 (an AVR int is 16 bits)
#define LOCK_PHASE (FRAME_TICKS / 2)          // where a frame should land: half a frame before the update
#define LOCK_MIN_EXTRA (-160)                 // -80 us per frame (the last slot's gap is >= 100 us)
#define LOCK_MAX_EXTRA 2000                   // +1 ms per frame while tracking
#define LOCK_LATE (FRAME_TICKS - 8000)        // a frame within 4 ms of the update: stretch to re-centre ...
#define LOCK_LATE_RUN 2                       // ... when this many frames in a row land there (one is a hiccup)

ISR(TIMER1_COMPA_vect) {
  if (pin_high) {
    *servo_port[slot] &= ~servo_mask[slot];
    pin_high = 0;
    if (restart) {  // the frame lock restarts the frame: update now, the next frame after restart_gap
      restart = 0;
      slot = 0;
      tick_at = OCR1A;
      OCR1A = restart_at;
      frame_tick = 1;
      return;
    }
    OCR1A += SLOT_TICKS - slot_pulse;
    if (++slot == N_SERVOS) {
      slot = 0;
      tick_at = OCR1A - (SLOT_TICKS - slot_pulse);  // the falling edge: the update's time
      OCR1A += frame_extra;
      frame_extra = 0;
      frame_tick = 1;
    }
  } else {
    slot_pulse = pulse_ticks[slot];
    *servo_port[slot] |= servo_mask[slot];
    pin_high = 1;
    OCR1A += slot_pulse;
  }
}

// ------------------------------------------------------------------ servo state (tenths of a degree)
static uint16_t target[N_SERVOS], current[N_SERVOS];
static const uint16_t SLEW_PER_FRAME = (uint16_t)((uint32_t)SLEW_DEG_S * 10 * 20 / 1000);  // per 20 ms

static uint16_t pulse_of(uint8_t i, uint16_t cmd) {
  int16_t w = SERVO_FLIPPED[i] ? (int16_t)(1800 - cmd) : (int16_t)cmd;
  w += SERVO_OFFSET_TENTHS[i];
  if (w < 0) w = 0;
  if (w > 1800) w = 1800;
  // ticks = 2 * (MIN + w/1800 * (MAX - MIN)) us, rounded
  uint32_t span2 = 2UL * (PULSE_MAX_US - PULSE_MIN_US);
  return (uint16_t)(2UL * PULSE_MIN_US + ((uint32_t)w * span2 + 900) / 1800);
}

static void slew_step(void) {
  uint16_t p[N_SERVOS];
  for (uint8_t i = 0; i < N_SERVOS; i++) {
    int16_t d = (int16_t)target[i] - (int16_t)current[i];
    if (d > (int16_t)SLEW_PER_FRAME) d = SLEW_PER_FRAME;
    if (d < -(int16_t)SLEW_PER_FRAME) d = -(int16_t)SLEW_PER_FRAME;
    current[i] += d;
    p[i] = pulse_of(i, current[i]);
  }
  noInterrupts();
  for (uint8_t i = 0; i < N_SERVOS; i++) pulse_ticks[i] = p[i];
  interrupts();
}

// ------------------------------------------------------------------ frame lock
static uint8_t arrivals = 0;      // SET_ANGLES in the current servo frame
static uint8_t single_run = 0;    // consecutive servo frames with exactly one SET_ANGLES
static uint8_t idle_frames = 255; // consecutive servo frames with none (a new stream after >= 3)
static uint8_t late_run = 0;      // consecutive SET_ANGLES that landed within 4 ms of the update

// A SET_ANGLES arrived: keep the servo frames in step with the host's (see the header).
static void lock_on_frame(void) {
#if !FRAME_LOCK
  return;  // a test build without the lock
#endif
  uint16_t now = TCNT1;
  uint16_t since = now - tick_at;  // ticks since the latest update (< 32.7 ms: 16-bit wrap is fine)
  arrivals++;
  if (idle_frames >= 3) {  // a new stream: restart the frame so that the next SET_ANGLES lands mid-frame
    // update after the pulse being sent (<= 2.5 ms, applying this frame), then the next update one frame and a
    // half after this arrival (half a frame after the next SET_ANGLES): the next frame starts that long after
    // this arrival, less its slots up to the last pulse's end
    noInterrupts();
    restart_at = now + (uint16_t)(FRAME_TICKS + LOCK_PHASE - (int32_t)(N_SERVOS - 1) * SLOT_TICKS) - pulse_ticks[N_SERVOS - 1];
    restart = 1;
    interrupts();
    idle_frames = 0;
    single_run = 0;
    late_run = 0;
    return;
  }
  // not one frame per servo frame (yet), or inside a frame already stretched: leave the frames be
  if (arrivals != 1 || single_run < 2 || since >= FRAME_TICKS) return;
  int32_t e = (int32_t)since - LOCK_PHASE;       // > 0: landed late in the frame -> stretch the next one
  if (since > LOCK_LATE) { if (late_run < 255) late_run++; } else late_run = 0;
  // late again: re-centre at once (<= +10 ms); else a fraction. One late frame alone is a host hiccup: re-centring
  // on it would put the frames after it early, where the slow shrink (-80 us per frame) takes ~75 frames back
  int32_t extra = late_run >= LOCK_LATE_RUN ? e : e / 8;
  if (late_run < LOCK_LATE_RUN) {
    if (extra < LOCK_MIN_EXTRA) extra = LOCK_MIN_EXTRA;
    if (extra > LOCK_MAX_EXTRA) extra = LOCK_MAX_EXTRA;
  }
  noInterrupts();
  frame_extra = (int16_t)extra;
  interrupts();
}

static void lock_on_update(void) {  // called at every servo frame update
  if (arrivals == 1) { if (single_run < 255) single_run++; } else single_run = 0;
  if (arrivals == 0) { if (idle_frames < 255) idle_frames++; } else idle_frames = 0;
  arrivals = 0;
}

// ------------------------------------------------------------------ link state
static uint8_t session = 0, state = ST_IDLE;
static uint32_t last_valid_ms = 0;
static uint32_t frames_ok = 0, dropped_bytes = 0, dropped_reported = 0;
static uint16_t n_bad_crc = 0, n_bad_len = 0, n_bad_type = 0, n_truncated = 0, watchdog_trips = 0;
static uint8_t event_seq = 0;

static void send_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len) {
  uint8_t head[4] = {PROTO_START, type, seq, len};
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 1; i < 4; i++) crc = _crc_xmodem_update(crc, head[i]);
  for (uint8_t i = 0; i < len; i++) crc = _crc_xmodem_update(crc, payload[i]);
  Serial.write(head, 4);
  if (len) Serial.write(payload, len);
  Serial.write((uint8_t)(crc >> 8));
  Serial.write((uint8_t)(crc & 0xFF));
}

static void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put32(uint8_t *p, uint32_t v) { put16(p, v & 0xFFFF); put16(p + 2, v >> 16); }

static void send_nack(uint8_t seq, uint8_t code, uint8_t detail, uint8_t type) {
  uint8_t p[LEN_NACK] = {code, detail, type};
  send_frame(T_NACK, seq, p, LEN_NACK);
}

static void send_ack(uint8_t seq, uint8_t type, uint8_t flags) {
  uint8_t p[LEN_ACK];
  uint32_t d = dropped_bytes - dropped_reported;
  dropped_reported = dropped_bytes;
  p[0] = type; p[1] = flags; put16(p + 2, d > 0xFFFF ? 0xFFFF : (uint16_t)d);
  send_frame(T_ACK, seq, p, LEN_ACK);
}

static void send_event(uint8_t code, uint8_t detail, uint16_t value) {
  uint8_t p[LEN_EVENT] = {code, detail, 0, 0};
  put16(p + 2, value);
  send_frame(T_EVENT, event_seq++, p, LEN_EVENT);
}

static void go_neutral(void) {
  for (uint8_t i = 0; i < N_SERVOS; i++) target[i] = NEUTRAL_TENTHS;
}

static void send_hello(uint8_t seq) {
  uint8_t p[LEN_HELLO_REPLY];
  uint8_t k = 0, mask = 0;
  p[k++] = PROTOCOL_VERSION; p[k++] = FW_VERSION_MAJOR; p[k++] = FW_VERSION_MINOR; p[k++] = N_SERVOS;
  put16(p + k, WATCHDOG_MS); k += 2;
  put16(p + k, SLEW_DEG_S); k += 2;
  for (uint8_t i = 0; i < N_SERVOS; i++) if (SERVO_FLIPPED[i]) mask |= 1 << i;
  p[k++] = mask;
  put16(p + k, NEUTRAL_TENTHS); k += 2;
  for (uint8_t i = 0; i < N_SERVOS; i++) { put16(p + k, SERVO_MIN_TENTHS[i]); put16(p + k + 2, SERVO_MAX_TENTHS[i]); k += 4; }
  for (uint8_t i = 0; i < N_SERVOS; i++) { put16(p + k, (uint16_t)SERVO_OFFSET_TENTHS[i]); k += 2; }
  send_frame(T_HELLO_REPLY, seq, p, k);
}

static void send_status(uint8_t seq) {
  uint8_t p[LEN_STATUS_REPLY];
  put32(p, frames_ok); put32(p + 4, dropped_bytes);
  put16(p + 8, n_bad_crc); put16(p + 10, n_bad_len); put16(p + 12, n_bad_type); put16(p + 14, n_truncated);
  put16(p + 16, watchdog_trips);
  p[18] = state; p[19] = session;
  for (uint8_t i = 0; i < N_SERVOS; i++) put16(p + 20 + 2 * i, current[i]);
  send_frame(T_STATUS_REPLY, seq, p, LEN_STATUS_REPLY);
}

static void handle(uint8_t type, uint8_t seq, const uint8_t *pl) {
  frames_ok++;
  last_valid_ms = millis();
  switch (type) {
    case T_HELLO:
      if (pl[0] != PROTOCOL_VERSION) { send_nack(seq, E_BAD_VERSION, PROTOCOL_VERSION, type); return; }
      session = 1; state = ST_IDLE;
      send_hello(seq);
      return;
    case T_PING:
      send_ack(seq, type, 0);
      return;
    case T_STATUS:
      send_status(seq);
      return;
    case T_STOP:
      go_neutral();
      state = ST_STOPPED;
      send_ack(seq, type, 0);
      return;
    case T_SET_ANGLES: {
      if (!session) { send_nack(seq, E_NO_SESSION, 0, type); return; }
      if (state == ST_STOPPED) { send_nack(seq, E_STOPPED, 0, type); return; }
      uint8_t flags = state == ST_WATCHDOG ? ACK_RESUMED : 0;
      for (uint8_t i = 0; i < N_SERVOS; i++) {
        uint16_t a = pl[2 * i] | ((uint16_t)pl[2 * i + 1] << 8);
        if (a < SERVO_MIN_TENTHS[i]) { a = SERVO_MIN_TENTHS[i]; flags |= ACK_CLAMPED; }
        if (a > SERVO_MAX_TENTHS[i]) { a = SERVO_MAX_TENTHS[i]; flags |= ACK_CLAMPED; }
        target[i] = a;
      }
      state = ST_RUNNING;
      lock_on_frame();
      send_ack(seq, type, flags);
      return;
    }
  }
}

// ------------------------------------------------------------------ receiver (same state machine as
// cpgjax.robot.protocol.Parser): a candidate starts at PROTO_START; a bad type, length or CRC drops only
// the start byte and scanning resumes at the next byte.
static uint8_t buf[PROTO_OVERHEAD + PROTO_MAX_PAYLOAD];
static uint8_t nbuf = 0;
static uint32_t cand_start_ms = 0;

static int8_t expected_len(uint8_t type) {
  switch (type) {
    case T_HELLO: return LEN_HELLO;
    case T_SET_ANGLES: return LEN_SET_ANGLES;
    case T_PING: return LEN_PING;
    case T_STOP: return LEN_STOP;
    case T_STATUS: return LEN_STATUS;
  }
  return -1;
}

static void drop_first(uint8_t code, uint8_t detail) {
  uint8_t seq = nbuf > 2 ? buf[2] : 0;
  switch (code) {
    case E_BAD_CRC: n_bad_crc++; break;
    case E_BAD_LENGTH: n_bad_len++; break;
    case E_BAD_TYPE: n_bad_type++; break;
    case E_TRUNCATED: n_truncated++; break;
  }
  dropped_bytes++;
  memmove(buf, buf + 1, --nbuf);
  send_nack(seq, code, detail, 0);
}

static void scan(void) {
  while (nbuf) {
    if (buf[0] != PROTO_START) {
      uint8_t i = 0;
      while (i < nbuf && buf[i] != PROTO_START) i++;
      dropped_bytes += i;
      memmove(buf, buf + i, nbuf - i);
      nbuf -= i;
      if (!nbuf) return;
      cand_start_ms = millis();
    }
    if (nbuf >= 2 && expected_len(buf[1]) < 0) { drop_first(E_BAD_TYPE, buf[1]); continue; }
    if (nbuf >= 4 && buf[3] != (uint8_t)expected_len(buf[1])) { drop_first(E_BAD_LENGTH, buf[3]); continue; }
    if (nbuf < 4) return;
    uint8_t n = PROTO_OVERHEAD + buf[3];
    if (nbuf < n) return;
    uint16_t crc = 0xFFFF;
    for (uint8_t i = 1; i < n - 2; i++) crc = _crc_xmodem_update(crc, buf[i]);
    if (crc != (((uint16_t)buf[n - 2] << 8) | buf[n - 1])) { drop_first(E_BAD_CRC, buf[2]); continue; }
    handle(buf[1], buf[2], buf + 4);
    memmove(buf, buf + n, nbuf - n);
    nbuf -= n;
    cand_start_ms = millis();
  }
}

static void feed(uint8_t b) {
  if (nbuf == sizeof(buf)) drop_first(E_BAD_LENGTH, buf[3]);  // cannot happen: lengths are checked first
  buf[nbuf++] = b;
  if (nbuf == 1) cand_start_ms = millis();
  scan();
}

// ------------------------------------------------------------------ setup / loop
void setup() {
  for (uint8_t i = 0; i < N_SERVOS; i++) {
    pinMode(SERVO_PINS[i], OUTPUT);
    digitalWrite(SERVO_PINS[i], LOW);
    servo_port[i] = portOutputRegister(digitalPinToPort(SERVO_PINS[i]));
    servo_mask[i] = digitalPinToBitMask(SERVO_PINS[i]);
    target[i] = current[i] = NEUTRAL_TENTHS;
    pulse_ticks[i] = pulse_of(i, NEUTRAL_TENTHS);
  }
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(CS11);  // normal mode, prescaler 8: 0.5 us ticks at 16 MHz
  TCNT1 = 0;
  OCR1A = 200;
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
  interrupts();
  Serial.begin(BAUD);
  send_event(EV_BOOT, FW_VERSION_MAJOR, FW_VERSION_MINOR);
}

void loop() {
  int n = Serial.available();
  while (n-- > 0) feed((uint8_t)Serial.read());
  uint32_t now = millis();
  if (nbuf && now - cand_start_ms > FRAME_TIMEOUT_MS) {
    drop_first(E_TRUNCATED, nbuf > 1 ? buf[1] : 0);
    scan();
  }
  if (state == ST_RUNNING && now - last_valid_ms > WATCHDOG_MS) {
    go_neutral();
    state = ST_WATCHDOG;
    watchdog_trips++;
    send_event(EV_WATCHDOG, 0, (uint16_t)(now - last_valid_ms));
  }
  if (frame_tick) {
    frame_tick = 0;
    slew_step();
    lock_on_update();
  }
}
