// ransac_eval built without OpenCV: no peers to compare against.
#include "peers.hpp"

namespace ransac_eval {

std::vector<Peer> peers(bool) { return {}; }
std::string peer_library() { return {}; }

}  // namespace ransac_eval
