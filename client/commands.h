// Subcommands of the `haustra` CLI. Each registers itself on the app and runs when chosen;
// argument parsing stays here, the work is done by core/ (and the proto client for the network
// commands).
#pragma once

namespace CLI {
class App;
}

namespace haustra::cli {

void AddSynthCommand(CLI::App& app);   // haustra synth [options] --out DIR
void AddEvalCommand(CLI::App& app);    // haustra eval SEQ [--pipeline] [--out DIR]
void AddReplayCommand(CLI::App& app);  // haustra replay SOURCE --server HOST:PORT ...
void AddBenchCommand(CLI::App& app);   // haustra bench --server HOST:PORT --sessions N ...
void AddHealthCommand(CLI::App& app);  // haustra health --server HOST:PORT
void AddCalibrateCommand(CLI::App& app);  // haustra calibrate IMAGES --board 7x6 --square-mm 2 --out F

}  // namespace haustra::cli
