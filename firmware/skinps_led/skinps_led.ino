// SKINPS-LED: reference firmware of the napari-skinps LED controller (protocol 1, docs/protocol.md).
//
// Four LedEngin LZC-A0MD40 RGBW emitters (thesis section 4.5.1): every die (red 625 nm, green 523 nm,
// blue 462 nm, white) is switched through the enable input of its constant-current driver; the camera's
// integration time per colour is set by holding its trigger input for the colour's exposure time
// (level-controlled "bulb" trigger mode). Wiring: firmware/README.md. Board: Arduino Uno / Nano (ATmega328P,
// 16 MHz) or any Arduino-core board with 18 free I/O pins; micros() resolution is 4 us on a 16 MHz AVR.
//
// Line protocol, 115200 8N1:  <seq> <VERB> [args...]*<CRC-8/SMBUS in 2 hex digits>\n
// Replies:  <seq> ACK <VERB> [payload...]*CC   or   <seq> NAK <code> <NAME> [detail...]*CC
// Events:   0 EVT BOOT SKINPS-LED <version>*CC,  0 EVT OVERTEMP TEMP=<C>*CC
// MULTI <us> <idx>:<colour>:<permille> ...: several dies in one exposure (spectral multiplexing), each at its
// own relative drive; realised as on-time within the exposure (centred), so any die pin works and the camera,
// which integrates the whole pulse, records permille/1000 of the die's full-drive light.
// Optional motorised analyser (HAVE_ANALYSER 1): a hobby servo turns the linear polariser in front of the lens
// between PAR (parallel to the LED polarisers) and CROSS; "POL PAR|CROSS" replies once it has settled.

#include <Arduino.h>
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#if HAVE_ANALYSER
#include <Servo.h>
#endif

// ---- configuration --------------------------------------------------------------------------------------
#define FIRMWARE_NAME "SKINPS-LED"
#define FIRMWARE_VERSION "1.0.0"
#define PROTOCOL_VERSION 1
#define BAUD 115200
#define N_LEDS 4
#define N_COLOURS 4
#define MAX_LINE 128                 // bytes per frame including "*CC\n"
#define MAX_TOKENS 12
#define MAX_MULTI_DIES 6             // dies per MULTI (keeps request and reply within MAX_LINE)
#define FULL_DRIVE_PERMILLE 1000
#define SETTLE_US 200UL              // die on -> trigger asserted, in TRIGGER <idx> <colour>
#define MIN_EXPOSURE_US 1UL
#define MAX_EXPOSURE_US 2000000UL
#define DEFAULT_EXPOSURE_US 10000UL
#define DIE_ON HIGH                  // level that enables a die's driver
#define DIE_OFF LOW
#define TRIGGER_ON HIGH              // level that makes the camera integrate (through the opto-coupler)
#define TRIGGER_OFF LOW
#define HAVE_THERMISTOR 1            // 10 k NTC on the heat sink; 0: no sensor, TEMP reads 0.0
#define TEMP_LIMIT_DC 700            // over-temperature limit, 0.1 C
#define TEMP_HYSTERESIS_DC 50        // cleared again 5.0 C below the limit
#define NTC_R0 10000.0               // NTC resistance at 25 C, ohm
#define NTC_BETA 3950.0              // NTC B value, K
#define NTC_SERIES 10000.0           // series resistor from +5 V to the ADC pin, ohm
#ifndef HAVE_ANALYSER
#define HAVE_ANALYSER 0              // 1: hobby servo turning the analyser (POL command, ID says POL=1)
#endif
#ifndef ANALYSER_PIN
#define ANALYSER_PIN 44              // servo signal pin (any digital pin; the Uno/Nano have none free, see README)
#endif
#ifndef ANALYSER_PAR_DEG
#define ANALYSER_PAR_DEG 0           // servo angle with the analyser parallel to the LED polarisers, degrees
#endif
#ifndef ANALYSER_CROSS_DEG
#define ANALYSER_CROSS_DEG 90        // servo angle with the analyser crossed (PAR + 90 for a direct mount)
#endif
#ifndef ANALYSER_SETTLE_MS
#define ANALYSER_SETTLE_MS 600       // turn + settle time before POL is acknowledged (at most 2000, protocol)
#endif
#if ANALYSER_SETTLE_MS > 2000
#error "ANALYSER_SETTLE_MS must be at most 2000: the protocol (and the host driver's wait) allows 2 s per POL"
#endif
#if ANALYSER_PAR_DEG < 0 || ANALYSER_PAR_DEG > 180 || ANALYSER_CROSS_DEG < 0 || ANALYSER_CROSS_DEG > 180
#error "ANALYSER_PAR_DEG and ANALYSER_CROSS_DEG must be servo angles in 0..180"
#endif
#if ANALYSER_PAR_DEG == ANALYSER_CROSS_DEG
#error "ANALYSER_PAR_DEG and ANALYSER_CROSS_DEG must differ (crossed is the parallel angle + 90 for a direct mount)"
#endif

// ---- pins (see firmware/README.md) ---------------------------------------------------------------------
// DIE_PIN[led][colour], colour order R, G, B, W.
static const uint8_t DIE_PIN[N_LEDS][N_COLOURS] = {
  {2, 3, 4, 5}, {6, 7, 8, 9}, {10, 11, 12, 13}, {A0, A1, A2, A3}};
static const uint8_t TRIGGER_PIN = A4;
static const uint8_t THERMISTOR_PIN = A5;
static const char COLOUR_LETTER[N_COLOURS] = {'R', 'G', 'B', 'W'};

enum ErrorCode {
  E_CHECKSUM = 1, E_FRAME = 2, E_UNKNOWN_COMMAND = 3, E_BAD_ARGUMENT = 4, E_BUSY = 5,
  E_OVER_TEMPERATURE = 6, E_BAD_STATE = 7, E_NOPOL = 8
};
static const char *const ERROR_NAME[] = {"", "CHECKSUM", "FRAME", "UNKNOWN_COMMAND", "BAD_ARGUMENT", "BUSY",
                                         "OVER_TEMPERATURE", "BAD_STATE", "NOPOL"};

// ---- state ----------------------------------------------------------------------------------------------
static uint8_t lit[N_LEDS];                  // per LED: bit 0 R, 1 G, 2 B, 3 W
static unsigned long exposureUs[N_COLOURS];
static unsigned long triggerCount = 0;
static bool overTemp = false;
static int tempDc = 0;                       // heat sink, 0.1 C
static unsigned long lastTempMs = 0;
static int8_t analyserState = -1;            // -1 NONE (no analyser / not turned since power-up), 0 PAR, 1 CROSS
static const char *const ANALYSER_NAME[] = {"PAR", "CROSS"};
#if HAVE_ANALYSER
static Servo analyser;
#endif

static char rxBuf[MAX_LINE + 1];
static uint8_t rxLen = 0;
static bool rxOverflow = false;
static char busyBuf[MAX_LINE + 1];           // lines received during an exposure
static uint8_t busyLen = 0;

static char lastRequest[MAX_LINE + 1];       // retry cache: last executed request and its reply
static int lastSeq = -1;
static char lastReply[MAX_LINE + 1];
static char reply[MAX_LINE + 1];

// ---- frames ---------------------------------------------------------------------------------------------
// CRC-8/SMBUS: polynomial 0x07, init 0x00, no reflection, no final XOR (check value 0xF4).
static uint8_t crc8(const char *data, size_t n) {
  uint8_t crc = 0;
  for (size_t i = 0; i < n; i++) {
    crc ^= (uint8_t)data[i];
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
  }
  return crc;
}

// Append "*CC\n" to the body in buf (which has room for MAX_LINE bytes) and send it.
static void finishAndSend(char *buf) {
  static const char HEX_DIGITS[] = "0123456789ABCDEF";
  size_t n = strlen(buf);
  if (n > MAX_LINE - 4) n = MAX_LINE - 4;
  uint8_t c = crc8(buf, n);
  buf[n] = '*';
  buf[n + 1] = HEX_DIGITS[c >> 4];
  buf[n + 2] = HEX_DIGITS[c & 15];
  buf[n + 3] = '\n';
  buf[n + 4] = '\0';
  Serial.write((const uint8_t *)buf, n + 4);
}

static void formatSeq(char *out, int seq) {
  if (seq < 0) strcpy(out, "?");
  else snprintf(out, 12, "%d", seq);
}

static void nak(const char *seqText, uint8_t code, const char *detail) {
  snprintf(reply, sizeof(reply) - 4, "%s NAK %u %s %s", seqText, (unsigned)code, ERROR_NAME[code], detail);
}

// Leading decimal sequence number of a line, or -1.
static int leadingSeq(const char *line) {
  int value = 0, digits = 0;
  while (line[digits] >= '0' && line[digits] <= '9' && digits < 4) value = value * 10 + (line[digits++] - '0');
  return (digits > 0 && line[digits] == ' ' && value >= 1 && value <= 255) ? value : -1;
}

static int colourIndex(const char *token) {
  if (token[0] == '\0' || token[1] != '\0') return -1;
  for (int c = 0; c < N_COLOURS; c++) if (token[0] == COLOUR_LETTER[c]) return c;
  return -1;
}

static int ledIndex(const char *token) {
  return (token[0] >= '0' && token[0] < '0' + N_LEDS && token[1] == '\0') ? token[0] - '0' : -1;
}

static bool parseMicros(const char *token, unsigned long *out) {
  if (token[0] == '\0' || strlen(token) > 7) return false;
  for (const char *p = token; *p; p++) if (*p < '0' || *p > '9') return false;
  unsigned long v = strtoul(token, NULL, 10);
  if (v < MIN_EXPOSURE_US || v > MAX_EXPOSURE_US) return false;
  *out = v;
  return true;
}

static void formatLeds(char *out) {
  static const char HEX_DIGITS[] = "0123456789ABCDEF";
  for (int i = 0; i < N_LEDS; i++) out[i] = HEX_DIGITS[lit[i] & 15];
  out[N_LEDS] = '\0';
}

static void formatTemp(char *out) {  // 0.1 C integer -> "31.5" (AVR snprintf has no %f)
  int t = tempDc < 0 ? -tempDc : tempDc;
  snprintf(out, 16, "%s%d.%d", tempDc < 0 ? "-" : "", t / 10, t % 10);
}

// ---- hardware -------------------------------------------------------------------------------------------
static void writeDie(int led, int colour, bool on) {
  digitalWrite(DIE_PIN[led][colour], on ? DIE_ON : DIE_OFF);
  if (on) lit[led] |= (uint8_t)(1u << colour);
  else lit[led] &= (uint8_t)~(1u << colour);
}

static void allOff() {
  for (int i = 0; i < N_LEDS; i++)
    for (int c = 0; c < N_COLOURS; c++) writeDie(i, c, false);
}

static bool anyLit() {
  for (int i = 0; i < N_LEDS; i++) if (lit[i]) return true;
  return false;
}

static void readTemperature() {
#if HAVE_THERMISTOR
  int adc = analogRead(THERMISTOR_PIN);
  if (adc <= 0 || adc >= 1023) { tempDc = 9990; return; }  // open or shorted sensor: treat as hot
  float r = NTC_SERIES * adc / (1023.0 - adc);              // NTC between the pin and GND
  float kelvin = 1.0 / (1.0 / 298.15 + log(r / NTC_R0) / NTC_BETA);
  tempDc = (int)((kelvin - 273.15) * 10.0);
#else
  tempDc = 0;
#endif
}

// Called in the main loop: switch everything off when the heat sink is too hot.
static void checkTemperature() {
  if (millis() - lastTempMs < 100) return;
  lastTempMs = millis();
  readTemperature();
#if HAVE_THERMISTOR
  if (tempDc >= TEMP_LIMIT_DC) overTemp = true;
  else if (tempDc < TEMP_LIMIT_DC - TEMP_HYSTERESIS_DC) overTemp = false;
#endif
  if (overTemp && anyLit()) {
    allOff();
    char body[MAX_LINE + 1], t[16];
    formatTemp(t);
    snprintf(body, sizeof(body) - 4, "0 EVT OVERTEMP TEMP=%s", t);
    finishAndSend(body);
  }
}

// During an exposure: answer any complete line with NAK BUSY (the host normally waits).
static void pollBusy() {
  while (Serial.available() > 0) {
    char ch = (char)Serial.read();
    if (ch == '\n') {
      busyBuf[busyLen] = '\0';
      char seqText[12], body[MAX_LINE + 1];
      formatSeq(seqText, leadingSeq(busyBuf));
      snprintf(body, sizeof(body) - 4, "%s NAK %d BUSY trigger running", seqText, E_BUSY);
      finishAndSend(body);
      busyLen = 0;
    } else if (busyLen < MAX_LINE) {
      busyBuf[busyLen++] = ch;
    }
  }
}

// Hold the camera trigger for us microseconds; returns the measured pulse width.
static unsigned long expose(unsigned long us) {
  unsigned long t0 = micros();
  digitalWrite(TRIGGER_PIN, TRIGGER_ON);
  while ((unsigned long)(micros() - t0) < us) pollBusy();
  digitalWrite(TRIGGER_PIN, TRIGGER_OFF);
  return micros() - t0;
}

#if HAVE_ANALYSER
// Turn the analyser to state (0 PAR, 1 CROSS) and wait until it has settled; a no-op when it is there already,
// so a repeated POL is acknowledged at once. The servo is attached at the first POL (limp until then).
static void turnAnalyser(int8_t state) {
  if (state == analyserState) return;
  if (!analyser.attached()) analyser.attach(ANALYSER_PIN);
  analyser.write(state == 0 ? ANALYSER_PAR_DEG : ANALYSER_CROSS_DEG);
  unsigned long t0 = millis();
  while ((unsigned long)(millis() - t0) < ANALYSER_SETTLE_MS) {  // lines meanwhile: NAK BUSY
    pollBusy();
    checkTemperature();  // a die left lit must still go off when too hot while the analyser turns
  }
  analyserState = state;
}
#endif

// Parse "<idx>:<colour>:<permille>" (permille 1..1000); false if malformed or out of range.
static bool parseDie(const char *token, int *led, int *colour, int *permille) {
  char idx[2] = {token[0], '\0'}, col[2] = {0, '\0'};
  if (token[0] == '\0' || token[1] != ':' || token[2] == '\0' || token[3] != ':') return false;
  col[0] = token[2];
  *led = ledIndex(idx);
  *colour = colourIndex(col);
  const char *p = token + 4;
  if (*p == '\0' || strlen(p) > 4) return false;
  for (const char *q = p; *q; q++) if (*q < '0' || *q > '9') return false;
  *permille = atoi(p);
  return true;
}

// Hold the camera trigger for us microseconds with the dies of level[][] lit: a die at full drive is lit before
// the trigger (after SETTLE_US); a dimmer one is lit for permille/1000 of the exposure, centred in it.
static unsigned long exposeMulti(unsigned long us, const uint16_t level[N_LEDS][N_COLOURS]) {
  unsigned long start[N_LEDS][N_COLOURS], stop[N_LEDS][N_COLOURS];
  for (int i = 0; i < N_LEDS; i++)
    for (int c = 0; c < N_COLOURS; c++) {
      unsigned long on = (unsigned long)((unsigned long long)us * level[i][c] / FULL_DRIVE_PERMILLE);
      start[i][c] = (us - on) / 2;
      stop[i][c] = start[i][c] + on;
      if (level[i][c] == FULL_DRIVE_PERMILLE) writeDie(i, c, true);
    }
  delayMicroseconds(SETTLE_US);
  unsigned long t0 = micros(), elapsed = 0;
  digitalWrite(TRIGGER_PIN, TRIGGER_ON);
  while ((elapsed = (unsigned long)(micros() - t0)) < us) {
    for (int i = 0; i < N_LEDS; i++)
      for (int c = 0; c < N_COLOURS; c++) {
        if (level[i][c] == 0 || level[i][c] == FULL_DRIVE_PERMILLE) continue;
        bool want = elapsed >= start[i][c] && elapsed < stop[i][c];
        if (want != (bool)(lit[i] & (1u << c))) writeDie(i, c, want);
      }
    pollBusy();
  }
  digitalWrite(TRIGGER_PIN, TRIGGER_OFF);
  unsigned long actual = micros() - t0;
  allOff();
  return actual;
}

// MULTI <us> <idx>:<colour>:<permille> [...]: every die off, the listed dies lit at their drive for one
// exposure of <us>, then all off. Reply: N= US= LEDS= (dies lit) ACT= D= (the dies, canonical order).
static void multi(const char *seqText, char **arg, int nargs) {
  if (nargs < 2 || nargs > 1 + MAX_MULTI_DIES)
    return nak(seqText, E_BAD_ARGUMENT, "MULTI takes <us> and 1..6 dies <idx>:<colour>:<permille>");
  unsigned long us;
  if (!parseMicros(arg[0], &us)) return nak(seqText, E_BAD_ARGUMENT, "microseconds not an integer in range");
  uint16_t level[N_LEDS][N_COLOURS];
  memset(level, 0, sizeof(level));
  for (int k = 1; k < nargs; k++) {
    int led, colour, permille;
    if (!parseDie(arg[k], &led, &colour, &permille))
      return nak(seqText, E_BAD_ARGUMENT, "die not <idx>:<colour>:<permille>");
    if (led < 0) return nak(seqText, E_BAD_ARGUMENT, "index not in 0..3");
    if (colour < 0) return nak(seqText, E_BAD_ARGUMENT, "colour not one of R,G,B,W");
    if (permille < 1 || permille > FULL_DRIVE_PERMILLE) return nak(seqText, E_BAD_ARGUMENT, "permille not in 1..1000");
    if (level[led][colour]) return nak(seqText, E_BAD_ARGUMENT, "die listed twice");
    level[led][colour] = (uint16_t)permille;
  }
  if (overTemp) return nak(seqText, E_OVER_TEMPERATURE, "heat sink at or above limit");
  allOff();
  uint8_t dies[N_LEDS];
  char leds[N_LEDS + 1], echo[MAX_MULTI_DIES * 9 + 1] = "";  // "3:W:1000," per die
  for (int i = 0; i < N_LEDS; i++) {
    dies[i] = 0;
    for (int c = 0; c < N_COLOURS; c++) {
      if (!level[i][c]) continue;
      dies[i] |= (uint8_t)(1u << c);
      char one[16];
      snprintf(one, sizeof(one), "%s%d:%c:%u", echo[0] ? "," : "", i, COLOUR_LETTER[c], (unsigned)level[i][c]);
      strncat(echo, one, sizeof(echo) - strlen(echo) - 1);
    }
  }
  unsigned long actual = exposeMulti(us, level);
  triggerCount++;
  static const char HEX_DIGITS[] = "0123456789ABCDEF";
  for (int i = 0; i < N_LEDS; i++) leds[i] = HEX_DIGITS[dies[i]];
  leds[N_LEDS] = '\0';
  snprintf(reply, sizeof(reply) - 4, "%s ACK MULTI N=%lu US=%lu LEDS=%s ACT=%lu D=%s", seqText, triggerCount, us,
           leds, actual, echo);
}

// ---- commands (each fills reply with a body, without "*CC") -------------------------------------------
static void execute(const char *seqText, char **tok, int n) {
  const char *verb = tok[1];
  int nargs = n - 2;
  char **arg = tok + 2;
  if (strcmp(verb, "ID") == 0) {
    if (nargs != 0) return nak(seqText, E_BAD_ARGUMENT, "ID takes 0 arguments");
    snprintf(reply, sizeof(reply) - 4, "%s ACK ID %s %s PROTO=%d LEDS=%d MULTI=1%s", seqText, FIRMWARE_NAME,
             FIRMWARE_VERSION, PROTOCOL_VERSION, N_LEDS, HAVE_ANALYSER ? " POL=1" : "");
  } else if (strcmp(verb, "LED") == 0) {
    if (nargs != 3) return nak(seqText, E_BAD_ARGUMENT, "LED takes 3 arguments");
    int led = ledIndex(arg[0]), colour = colourIndex(arg[1]);
    bool on = strcmp(arg[2], "ON") == 0;
    if (led < 0) return nak(seqText, E_BAD_ARGUMENT, "index not in 0..3");
    if (colour < 0) return nak(seqText, E_BAD_ARGUMENT, "colour not one of R,G,B,W");
    if (!on && strcmp(arg[2], "OFF") != 0) return nak(seqText, E_BAD_ARGUMENT, "state not ON or OFF");
    if (on && overTemp) return nak(seqText, E_OVER_TEMPERATURE, "heat sink at or above limit");
    writeDie(led, colour, on);
    snprintf(reply, sizeof(reply) - 4, "%s ACK LED %s %s %s", seqText, arg[0], arg[1], arg[2]);
  } else if (strcmp(verb, "ALLOFF") == 0) {
    if (nargs != 0) return nak(seqText, E_BAD_ARGUMENT, "ALLOFF takes 0 arguments");
    allOff();
    snprintf(reply, sizeof(reply) - 4, "%s ACK ALLOFF", seqText);
  } else if (strcmp(verb, "EXPOSE") == 0) {
    if (nargs != 2) return nak(seqText, E_BAD_ARGUMENT, "EXPOSE takes 2 arguments");
    int colour = colourIndex(arg[0]);
    unsigned long us;
    if (colour < 0) return nak(seqText, E_BAD_ARGUMENT, "colour not one of R,G,B,W");
    if (!parseMicros(arg[1], &us)) return nak(seqText, E_BAD_ARGUMENT, "microseconds not an integer in range");
    exposureUs[colour] = us;
    snprintf(reply, sizeof(reply) - 4, "%s ACK EXPOSE %s %lu", seqText, arg[0], us);
  } else if (strcmp(verb, "TRIGGER") == 0) {
    if (nargs > 2) return nak(seqText, E_BAD_ARGUMENT, "TRIGGER takes 0 or 1 or 2 arguments");
    int colour = -1, led = -1;
    bool pulse = nargs == 2;
    if (pulse) {
      led = ledIndex(arg[0]);
      colour = colourIndex(arg[1]);
      if (led < 0) return nak(seqText, E_BAD_ARGUMENT, "index not in 0..3");
      if (colour < 0) return nak(seqText, E_BAD_ARGUMENT, "colour not one of R,G,B,W");
      if (overTemp) return nak(seqText, E_OVER_TEMPERATURE, "heat sink at or above limit");
    } else if (nargs == 1) {
      colour = colourIndex(arg[0]);
      if (colour < 0) return nak(seqText, E_BAD_ARGUMENT, "colour not one of R,G,B,W");
    } else {
      uint8_t colours = 0;
      for (int i = 0; i < N_LEDS; i++) colours |= lit[i];
      if (colours == 0) return nak(seqText, E_BAD_STATE, "no die lit; send LED first or TRIGGER <idx> <colour>");
      for (int c = 0; c < N_COLOURS; c++) if (colours == (1u << c)) colour = c;
      if (colour < 0) return nak(seqText, E_BAD_STATE, "dies of several colours lit; send TRIGGER <colour>");
    }
    if (pulse) {
      allOff();
      writeDie(led, colour, true);
      delayMicroseconds(SETTLE_US);
    }
    char leds[N_LEDS + 1];
    formatLeds(leds);
    unsigned long actual = expose(exposureUs[colour]);
    triggerCount++;
    if (pulse) allOff();
    snprintf(reply, sizeof(reply) - 4, "%s ACK TRIGGER N=%lu C=%c US=%lu LEDS=%s ACT=%lu", seqText, triggerCount,
             COLOUR_LETTER[colour], exposureUs[colour], leds, actual);
  } else if (strcmp(verb, "MULTI") == 0) {
    multi(seqText, arg, nargs);
  } else if (strcmp(verb, "STATUS") == 0) {
    if (nargs != 0) return nak(seqText, E_BAD_ARGUMENT, "STATUS takes 0 arguments");
    char leds[N_LEDS + 1], t[16];
    formatLeds(leds);
    formatTemp(t);
    snprintf(reply, sizeof(reply) - 4,
             "%s ACK STATUS LEDS=%s R=%lu G=%lu B=%lu W=%lu TEMP=%s TRIG=%lu OT=%d POL=%s", seqText, leds,
             exposureUs[0], exposureUs[1], exposureUs[2], exposureUs[3], t, triggerCount, overTemp ? 1 : 0,
             analyserState < 0 ? "NONE" : ANALYSER_NAME[analyserState]);
  } else if (strcmp(verb, "POL") == 0) {
#if HAVE_ANALYSER
    if (nargs != 1) return nak(seqText, E_BAD_ARGUMENT, "POL takes 1 arguments");
    int8_t state = strcmp(arg[0], "PAR") == 0 ? 0 : strcmp(arg[0], "CROSS") == 0 ? 1 : -1;
    if (state < 0) return nak(seqText, E_BAD_ARGUMENT, "state not PAR or CROSS");
    turnAnalyser(state);
    snprintf(reply, sizeof(reply) - 4, "%s ACK POL %s", seqText, ANALYSER_NAME[state]);
#else
    nak(seqText, E_NOPOL, "no analyser fitted");
#endif
  } else {
    nak(seqText, E_UNKNOWN_COMMAND, "not one of ID,LED,ALLOFF,EXPOSE,TRIGGER,MULTI,STATUS,POL");
  }
}

// One received line (without '\n'): check it, answer from the retry cache or execute, and reply.
static void handleLine(char *line, bool overflow) {
  size_t n = strlen(line);
  if (n > 0 && line[n - 1] == '\r') line[--n] = '\0';
  char seqText[12];
  formatSeq(seqText, leadingSeq(line));
  char *star = strrchr(line, '*');
  bool ascii = true;
  for (size_t i = 0; i < n; i++) if (line[i] < 0x20 || line[i] > 0x7E) ascii = false;
  if (overflow || !ascii || star == NULL || strlen(star) != 3 || !isxdigit(star[1]) || !isxdigit(star[2])) {
    nak(seqText, E_FRAME, "expected <seq> <VERB> [args] and a CRC trailer");
  } else if (crc8(line, (size_t)(star - line)) != (uint8_t)strtoul(star + 1, NULL, 16)) {
    nak(seqText, E_CHECKSUM, "request checksum mismatch");
  } else if (leadingSeq(line) < 0) {
    nak("?", E_FRAME, "host seq must be 1..255");
  } else if (leadingSeq(line) == lastSeq && strcmp(line, lastRequest) == 0) {
    strcpy(reply, lastReply);  // a retry: resend, do not execute twice
    Serial.write((const uint8_t *)reply, strlen(reply));
    return;
  } else {
    int seq = leadingSeq(line);
    char body[MAX_LINE + 1];
    size_t bodyLen = (size_t)(star - line);
    memcpy(body, line, bodyLen);
    body[bodyLen] = '\0';
    char *tok[MAX_TOKENS];
    int ntok = 0;
    bool single = strstr(body, "  ") == NULL && body[bodyLen - 1] != ' ';
    for (char *p = strtok(body, " "); p != NULL && ntok < MAX_TOKENS; p = strtok(NULL, " ")) tok[ntok++] = p;
    if (!single || ntok < 2) nak(seqText, E_FRAME, "expected <seq> <VERB> [args] and a CRC trailer");
    else execute(seqText, tok, ntok);
    finishAndSend(reply);
    lastSeq = seq;
    strncpy(lastRequest, line, MAX_LINE);
    strncpy(lastReply, reply, MAX_LINE);
    return;
  }
  finishAndSend(reply);  // rejected frames are not cached
}

// ---- Arduino entry points -----------------------------------------------------------------------------
void setup() {
  for (int i = 0; i < N_LEDS; i++)
    for (int c = 0; c < N_COLOURS; c++) {
      pinMode(DIE_PIN[i][c], OUTPUT);
      digitalWrite(DIE_PIN[i][c], DIE_OFF);
    }
  pinMode(TRIGGER_PIN, OUTPUT);
  digitalWrite(TRIGGER_PIN, TRIGGER_OFF);
  for (int c = 0; c < N_COLOURS; c++) exposureUs[c] = DEFAULT_EXPOSURE_US;
  memset(lit, 0, sizeof(lit));
  Serial.begin(BAUD);
  readTemperature();
  char body[MAX_LINE + 1];
  snprintf(body, sizeof(body) - 4, "0 EVT BOOT %s %s", FIRMWARE_NAME, FIRMWARE_VERSION);
  finishAndSend(body);
}

void loop() {
  checkTemperature();
  while (Serial.available() > 0) {
    char ch = (char)Serial.read();
    if (ch == '\n') {
      rxBuf[rxLen] = '\0';
      handleLine(rxBuf, rxOverflow);
      rxLen = 0;
      rxOverflow = false;
    } else if (rxLen < MAX_LINE - 1) {
      rxBuf[rxLen++] = ch;
    } else {
      rxOverflow = true;  // keep discarding until the newline, then NAK FRAME
    }
  }
}
