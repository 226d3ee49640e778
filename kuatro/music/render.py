"""Audio: a MIDI file rendered to WAV with the FluidSynth command line and a GM soundfont.

    render_wav("performance.mid", "performance.wav")        # FluidR3_GM, 44.1 kHz

The soundfont is, in order: the ``soundfont`` argument, the ``KUATRO_SOUNDFONT`` environment
variable, then the usual install places (Debian's ``fluid-soundfont-gm``, Homebrew, ...).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import mido

from kuatro.errors import KuatroError

SOUNDFONT_ENV = "KUATRO_SOUNDFONT"
SOUNDFONT_PLACES = (
    "/usr/share/sounds/sf2/FluidR3_GM.sf2",  # Debian/Ubuntu fluid-soundfont-gm
    "/usr/share/sounds/sf2/default-GM.sf2",
    "/usr/share/soundfonts/FluidR3_GM.sf2",  # Fedora, Arch soundfont-fluid
    "/usr/share/soundfonts/default.sf2",
    "/usr/local/share/soundfonts/default.sf2",
    "/opt/homebrew/share/soundfonts/default.sf2",
    "/usr/share/sounds/sf2/TimGM6mb.sf2",
)
INSTALL_HINT = "install FluidSynth (Debian/Ubuntu: apt install fluidsynth; macOS: brew install fluid-synth)"
SOUNDFONT_HINT = (
    "install a General MIDI soundfont (Debian/Ubuntu: apt install fluid-soundfont-gm) "
    f"or point {SOUNDFONT_ENV} at an .sf2 file"
)


def find_soundfont(soundfont: str | os.PathLike[str] | None = None) -> Path:
    """The soundfont to use. :raises KuatroError: none given and none installed, or the one
    given does not exist."""
    chosen = soundfont if soundfont is not None else os.environ.get(SOUNDFONT_ENV) or None
    if chosen is not None:
        path = Path(chosen).expanduser()
        if not path.is_file():
            origin = "soundfont" if soundfont is not None else SOUNDFONT_ENV
            raise KuatroError(f"{origin} {str(path)!r}: no such soundfont file")
        return path
    for place in SOUNDFONT_PLACES:
        if Path(place).is_file():
            return Path(place)
    raise KuatroError(
        f"no General MIDI soundfont found (looked in {', '.join(SOUNDFONT_PLACES[:3])}, ...): {SOUNDFONT_HINT}"
    )


def find_fluidsynth() -> str:
    """The ``fluidsynth`` executable. :raises KuatroError: not installed."""
    exe = shutil.which("fluidsynth")
    if exe is None:
        raise KuatroError(f"audio rendering needs the fluidsynth program, which is not on PATH: {INSTALL_HINT}")
    return exe


def render_wav(
    midi_path: str | os.PathLike[str],
    wav_path: str | os.PathLike[str],
    soundfont: str | os.PathLike[str] | None = None,
    sample_rate: int = 44100,
    *,
    gain: float = 0.6,
    timeout_s: float = 600.0,
) -> Path:
    """Render ``midi_path`` to a 16-bit stereo WAV at ``wav_path`` (written whole or not at
    all: FluidSynth writes a temporary file that is renamed when complete).

    :raises KuatroError: fluidsynth or a soundfont missing (says what to install), the MIDI
        file missing or unreadable, or FluidSynth failing (with its last words).
    """
    midi = Path(midi_path)
    wav = Path(wav_path)
    if not midi.is_file():
        raise KuatroError(f"{midi}: no such MIDI file to render")
    if not (isinstance(sample_rate, int) and 8000 <= sample_rate <= 192000):
        raise KuatroError(f"sample rate {sample_rate!r}: expected a whole number of Hz in 8000..192000")
    try:  # FluidSynth exits 0 with an empty WAV for a broken file: check it first
        mido.MidiFile(midi)
    except (OSError, EOFError, ValueError, KeyError, IndexError) as e:
        raise KuatroError(f"{midi}: not a readable MIDI file: {e}") from e
    exe = find_fluidsynth()
    sf2 = find_soundfont(soundfont)
    wav.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{wav.name}.", suffix=".wav", dir=wav.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    # -n no MIDI input driver, -i no shell, -F render to file (no audio driver: works headless),
    # -T wav so the temporary name's suffix does not matter, -q quiet.
    cmd = [
        exe,
        "-n",
        "-i",
        "-q",
        "-F",
        str(tmp),
        "-T",
        "wav",
        "-r",
        str(sample_rate),
        "-g",
        f"{gain:g}",
        str(sf2),
        str(midi),
    ]
    try:
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired as e:
            raise KuatroError(f"fluidsynth took longer than {timeout_s:g} s rendering {midi}") from e
        except OSError as e:
            raise KuatroError(f"could not run {exe}: {e}") from e
        output = f"{done.stderr}\n{done.stdout}"
        # FluidSynth exits 0 and renders silence when the soundfont does not load.
        font_failed = "Failed to load" in output
        if done.returncode != 0 or font_failed or not tmp.is_file() or tmp.stat().st_size <= 44:
            lines = [line for line in output.strip().splitlines() if line.strip()]
            words = [line for line in lines if "Failed to load" in line][-1:] if font_failed else lines[-3:]
            raise KuatroError(
                f"fluidsynth failed rendering {midi} (exit {done.returncode}): {' / '.join(words) or 'no output'}"
            )
        # mkstemp makes the file private (0600); a rendered WAV is an ordinary user file.
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, wav)
    finally:
        tmp.unlink(missing_ok=True)
    return wav
