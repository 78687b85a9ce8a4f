# The state of the light that governs the ego, one per frame
std_msgs/Header header
bool has_light          # false: no light governs the ego now
uint32 light_id         # id from CarlaTrafficLightInfo, 0 when has_light is false
uint8 RED=0
uint8 YELLOW=1
uint8 GREEN=2
uint8 OFF=3
uint8 UNKNOWN=4
uint8 state
float32 confidence      # 0..1; 1 for human labels
