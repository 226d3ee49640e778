// Kuatro -> SuperCollider: a piece's notes (the osc view's events=1) played by one SynthDef
// through one output per speaker, each note with the spatial view's gains for its place.
//
//   sclang examples/patches/kuatro-events.scd          (boots scsynth with 4 outputs, listens on 57120)
//   kuatro perform liminal \
//       --view spatial:speakers=quad,output=gains,announce=1,target=127.0.0.1:57120 \
//       --view osc:127.0.0.1:57120,events=1,scene=0
//
// List the spatial view before the osc view: then a note's gains (/kuatro/gains/note, then
// /kuatro/gains) arrive before the note itself. A note without a place sounds on every speaker
// alike. /kuatro/section and /kuatro/end are posted; /kuatro/end also frees what still sounds.
//
// Environment (all optional): KUATRO_SC_PORT (57120), KUATRO_SC_SPEAKERS (4). For tests and
// offline listening: KUATRO_SC_NRT=out.wav renders what was heard, one note after another,
// without a sound card (scsynth in non-real-time mode) once /kuatro/end arrives or
// KUATRO_SC_SECONDS (20) have passed, writes KUATRO_SC_LOG (one line per note), and exits.
(
var port = ("KUATRO_SC_PORT".getenv ? "57120").asInteger;
var speakers = ("KUATRO_SC_SPEAKERS".getenv ? "4").asInteger;
var nrt = "KUATRO_SC_NRT".getenv;
var seconds = ("KUATRO_SC_SECONDS".getenv ? "20").asFloat;
var logPath = "KUATRO_SC_LOG".getenv;
var noteObject = Dictionary.new;  // [pitch, channel] -> spatial object of its place
var objectGains = Dictionary.new; // spatial object -> its gains, one per speaker
var heard = List.new;             // NRT: [pitch, velocity, gains, how]
var gainsOf, play, finish, finished = false, def;

def = SynthDef(\kuatroNote, { |freq = 440, amp = 0.1, dur = 0.15|
	// A flat envelope of fixed length: every note's energy is amp^2 * dur / 2 on each speaker,
	// times that speaker's gain squared (what the test measures).
	var env = EnvGen.kr(Env.linen(0.005, dur, 0.005), doneAction: 2);
	Out.ar(0, SinOsc.ar(freq) * env * amp * \gains.kr(Array.fill(speakers, { speakers.reciprocal.sqrt })));
});

gainsOf = { |pitch, channel|
	var obj = noteObject[[pitch, channel]];
	var g = obj !? { objectGains[obj] };
	if(g.notNil and: { g.size == speakers }) { [g, "spatial"] } { [Array.fill(speakers, { speakers.reciprocal.sqrt }), "even"] };
};

play = { |pitch, velocity, duration, channel|
	var found = gainsOf.(pitch, channel);
	var amp = velocity / 127 * 0.3;
	if(nrt.notNil) {
		heard.add([pitch, velocity, found[0], found[1]]);
	} {
		Synth(\kuatroNote, [\freq, pitch.midicps, \amp, amp, \dur, duration.clip(0.05, 4), \gains, found[0]]);
	};
};

finish = {
	var score, file, step = 0.25, dur = 0.15;
	if(finished.not) {
		finished = true;
		if(logPath.notNil) {
			file = File(logPath, "w");
			heard.do { |n| file.write("note % % % %\n".format(n[0], n[1], n[3], n[2].collect(_.asStringPrec(6)).join(" "))) };
			file.close;
		};
		score = Score([[0.0, ['/d_recv', def.asBytes]]]);
		heard.do { |n, i|
			var id = 1000 + i, t = 0.1 + (i * step);
			score.add([t, [\s_new, \kuatroNote, id, 0, 0, \freq, n[0].midicps, \amp, n[1] / 127 * 0.3, \dur, dur],
				[\n_setn, id, \gains, speakers] ++ n[2]]);
		};
		score.add([0.1 + (heard.size * step) + 0.3, [\c_set, 0, 0]]);
		score.recordNRT(
			outputFilePath: nrt, headerFormat: "WAV", sampleFormat: "int16", sampleRate: 48000,
			options: ServerOptions.new.numOutputBusChannels_(speakers),
			duration: 0.1 + (heard.size * step) + 0.3,
			action: { "kuatro-events: rendered % notes to %".format(heard.size, nrt).postln; 0.exit }
		);
	};
};

thisProcess.openUDPPort(port);
OSCdef(\kuatroGainsNote, { |msg| noteObject[[msg[2], msg[5]]] = msg[1] }, '/kuatro/gains/note');
OSCdef(\kuatroGains, { |msg| objectGains[msg[1]] = msg[2..] }, '/kuatro/gains');
OSCdef(\kuatroGone, { |msg| objectGains.removeAt(msg[1]) }, '/kuatro/gains/gone');
OSCdef(\kuatroNote, { |msg| play.(msg[1], msg[2], msg[3], msg[4]) }, '/kuatro/note');
OSCdef(\kuatroSection, { |msg| "kuatro-events: section %".format(msg[1]).postln }, '/kuatro/section');
OSCdef(\kuatroEnd, { |msg|
	"kuatro-events: the performance ended (%)".format(msg[1]).postln;
	if(nrt.notNil) { finish.() } { Server.default.freeAll };
}, '/kuatro/end');

if(nrt.notNil) {
	SystemClock.sched(seconds, { finish.(); nil });
	"kuatro-events: listening on % (rendering to %)".format(port, nrt).postln;
} {
	Server.default.options.numOutputBusChannels = speakers;
	Server.default.waitForBoot { def.add; "kuatro-events: listening on %, % speakers".format(port, speakers).postln };
};
)
